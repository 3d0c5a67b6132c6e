/* fuzz_common.c — the temporary file the file-reading targets share. */
#define _DEFAULT_SOURCE /* mkstemps */
#include "fuzz.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

int fuzz_accepted;

static char temp_path[4096];
static const char *temp_suffix = "";

static void remove_temp(void)
{
    if (temp_path[0]) unlink(temp_path);
}

const char *fuzz_write_temp(const uint8_t *data, size_t size, const char *suffix)
{
    if (!temp_path[0] || strcmp(suffix, temp_suffix) != 0) {
        remove_temp();
        /* Memory-backed /dev/shm where there is one: 100x the inputs per second of a disk. */
        const char *dir = getenv("GRAF_CL_FUZZ_TMPDIR");
        if (!dir || !*dir) dir = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : getenv("TMPDIR");
        snprintf(temp_path, sizeof temp_path, "%s/graf_cl_fuzz_XXXXXX%s", dir && *dir ? dir : "/tmp", suffix);
        int fd = mkstemps(temp_path, (int)strlen(suffix));
        if (fd < 0) {
            temp_path[0] = '\0';
            return NULL;
        }
        close(fd);
        temp_suffix = suffix;
        static int registered;
        if (!registered++) atexit(remove_temp);
    }
    FILE *f = fopen(temp_path, "wb");
    if (!f) return NULL;
    size_t n = size ? fwrite(data, 1, size, f) : 0;
    if (fclose(f) != 0 || n != size) return NULL;
    return temp_path;
}

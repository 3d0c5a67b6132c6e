/* graf-cl devices and graf-cl kernels — what the library can run on, and what it carries. */
#include "commands.h"
#include "graf_cl.h"

#include <stdio.h>

static void print_device(unsigned p, const char *pname, unsigned d, const char *dname, void *user)
{
    (void)user;
    printf("%u:%u  %s | %s\n", p, d, pname, dname);
}

int cmd_devices(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    graf_status st = graf_enumerate_devices(print_device, NULL);
    return st == GRAF_SUCCESS ? 0 : 1;
}

/* graf-cl kernels — the embedded kernel families, one a line. */
int cmd_kernels(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    for (const char *const *f = graf_kernel_families(); *f; ++f) printf("%s\n", *f);
    return 0;
}

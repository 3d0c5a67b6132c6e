/* graf-cl devices — what GRAF_CL_DEVICE can choose from. */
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

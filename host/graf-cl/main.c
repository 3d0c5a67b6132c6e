/* graf-cl — the libgraf_cl command-line tool. */
#include "commands.h"
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct command {
    const char *name;
    int (*run)(int argc, char **argv);
    const char *summary;
} command;

static const command commands[] = {
    {"devices", cmd_devices, "list the OpenCL devices GRAF_CL_DEVICE can select"},
    {"smoke", cmd_smoke, "build the kernels on a device and check them against the CPU"},
    {"options", cmd_options, "print the OpenCL build options for a configuration"},
    {"kernels", cmd_kernels, "list the kernel families embedded in the library"},
    {"inspect", cmd_inspect, "list the tensors of .safetensors and .npy files"},
    {"render", cmd_render, "render images from a generator checkpoint"},
    {"dataset", cmd_dataset, "render a chair dataset (Aubry or GRAF layout) from chairs or OBJ meshes"},
    {"train", cmd_train, "train GRAF on an image folder from a GRAF-style YAML config"},
    {"sample", cmd_sample, "GRAF's test grid and rotation/elevation GIFs of a trained generator"},
    {"chairs", cmd_chairs, "train, sample and evaluate the Learning-to-Generate-Chairs generator"},
};

static void usage(FILE *out)
{
    fprintf(out, "usage: graf-cl COMMAND [ARGS]\n\ncommands:\n");
    for (size_t i = 0; i < sizeof commands / sizeof *commands; ++i)
        fprintf(out, "  %-10s %s\n", commands[i].name, commands[i].summary);
    fprintf(out, "\nenvironment: GRAF_CL_DEVICE=platform:device, GRAF_CL_KERNEL_DIR=folder\n");
}

int main(int argc, char **argv)
{
    if (argc < 2 || strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "--help") == 0) {
        usage(argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    /* Commands print their own one-line errors; the library's log is opt-in. */
    if (getenv("GRAF_CL_LOG_LEVEL")) graf_set_log_callback(graf_log_to_stderr, NULL);
    for (size_t i = 0; i < sizeof commands / sizeof *commands; ++i)
        if (strcmp(argv[1], commands[i].name) == 0) return commands[i].run(argc - 1, argv + 1);
    fprintf(stderr, "graf-cl: unknown command '%s'\n", argv[1]);
    usage(stderr);
    return 2;
}

/* commands.h — the graf-cl subcommands; one file each, public API only. */
#ifndef GRAF_CL_COMMANDS_H
#define GRAF_CL_COMMANDS_H

int cmd_devices(int argc, char **argv);
int cmd_smoke(int argc, char **argv);
int cmd_options(int argc, char **argv);
int cmd_kernels(int argc, char **argv);
int cmd_inspect(int argc, char **argv);
int cmd_render(int argc, char **argv);
int cmd_dataset(int argc, char **argv);
int cmd_train(int argc, char **argv);
int cmd_sample(int argc, char **argv);
int cmd_chairs(int argc, char **argv);

#endif

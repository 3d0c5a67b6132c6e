/* train_nompi.c — train_parallel.h without MPI: always one process. */
#include "train_parallel.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The number of processes a launcher announced (Open MPI, MPICH/Hydra, PMIx/Slurm). */
static long launcher_size(void)
{
    const char *names[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "SLURM_NTASKS"};
    for (size_t i = 0; i < sizeof names / sizeof *names; ++i) {
        const char *v = getenv(names[i]);
        if (v && *v) return strtol(v, NULL, 10);
    }
    return 1;
}

int train_parallel_start(train_parallel *p, int *argc, char ***argv, char *err, size_t err_len)
{
    (void)argc;
    (void)argv;
    memset(p, 0, sizeof *p);
    p->size = 1;
    long n = launcher_size();
    if (n > 1) {
        snprintf(err, err_len,
                 "started by an MPI launcher with %ld processes, but this graf-cl was built without MPI "
                 "(install libopenmpi-dev and configure with meson -Dmpi=enabled); each process would train "
                 "alone",
                 n);
        return -1;
    }
    return 0;
}

graf_status train_parallel_allreduce(void *user, void *data, size_t count, graf_dtype dtype, char *err,
                                     size_t err_len)
{
    (void)user;
    (void)data;
    (void)count;
    (void)dtype;
    (void)err;
    (void)err_len;
    return GRAF_SUCCESS; /* the sum over one process */
}

int train_parallel_any(train_parallel *p, int flag)
{
    (void)p;
    return flag != 0;
}

int train_parallel_end(train_parallel *p, int code)
{
    (void)p;
    return code;
}

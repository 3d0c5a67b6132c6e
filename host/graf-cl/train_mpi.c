/* train_mpi.c — train_parallel.h over MPI (Open MPI; any MPI-3 works):
 * MPI_Init when a launcher started the process, one MPI_Allreduce
 * (MPI_IN_PLACE, MPI_SUM) per fused buffer, the local rank from a
 * shared-memory split of the world. Compiled only when meson finds MPI. */
#include "train_parallel.h"

#include <limits.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A launcher's environment (Open MPI, MPICH/Hydra, PMIx, Slurm's srun). A
 * plain `graf-cl train` does not start MPI, so it needs no MPI runtime. */
static int started_by_launcher(void)
{
    const char *names[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK", "SLURM_PROCID"};
    for (size_t i = 0; i < sizeof names / sizeof *names; ++i)
        if (getenv(names[i])) return 1;
    return 0;
}

static void mpi_message(int code, char *err, size_t err_len, const char *what)
{
    char text[MPI_MAX_ERROR_STRING];
    int n = 0;
    if (MPI_Error_string(code, text, &n) != MPI_SUCCESS) snprintf(text, sizeof text, "MPI error %d", code);
    snprintf(err, err_len, "%s: %s", what, text);
}

int train_parallel_start(train_parallel *p, int *argc, char ***argv, char *err, size_t err_len)
{
    memset(p, 0, sizeof *p);
    p->size = 1;
    if (!started_by_launcher()) return 0;
    int rc = MPI_Init(argc, argv);
    if (rc != MPI_SUCCESS) {
        mpi_message(rc, err, err_len, "MPI_Init");
        return -1;
    }
    p->active = 1;
    /* Errors come back as codes (the default handler aborts the job). */
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    MPI_Comm_rank(MPI_COMM_WORLD, &p->rank);
    MPI_Comm_size(MPI_COMM_WORLD, &p->size);
    MPI_Comm node;
    rc = MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, p->rank, MPI_INFO_NULL, &node);
    if (rc != MPI_SUCCESS) {
        mpi_message(rc, err, err_len, "MPI_Comm_split_type");
        return -1;
    }
    const char *split = getenv("GRAF_CL_MPI_SPLIT_WAIT");
    p->split_wait = split && !strcmp(split, "1");
    MPI_Comm_rank(node, &p->local_rank);
    MPI_Comm_free(&node);
    return 0;
}

graf_status train_parallel_allreduce(void *user, void *data, size_t count, graf_dtype dtype, char *err,
                                     size_t err_len)
{
    train_parallel *p = user;
    if (!p->active) return GRAF_SUCCESS;
    MPI_Datatype type = dtype == GRAF_DTYPE_FLOAT64 ? MPI_DOUBLE : MPI_FLOAT;
    size_t es = dtype == GRAF_DTYPE_FLOAT64 ? sizeof(double) : sizeof(float);
    double t0 = MPI_Wtime();
    if (p->split_wait) {
        int rc = MPI_Barrier(MPI_COMM_WORLD);
        if (rc != MPI_SUCCESS) {
            mpi_message(rc, err, err_len, "MPI_Barrier");
            return GRAF_ERROR_IO;
        }
        double t1 = MPI_Wtime();
        p->wait_seconds += t1 - t0;
        t0 = t1;
    }
    /* MPI counts are int: a buffer above 2^31 − 1 values goes in pieces. */
    for (size_t at = 0; at < count;) {
        size_t n = count - at < (size_t)INT_MAX ? count - at : (size_t)INT_MAX;
        int rc = MPI_Allreduce(MPI_IN_PLACE, (char *)data + at * es, (int)n, type, MPI_SUM, MPI_COMM_WORLD);
        if (rc != MPI_SUCCESS) {
            mpi_message(rc, err, err_len, "MPI_Allreduce");
            return GRAF_ERROR_IO;
        }
        at += n;
    }
    p->mpi_seconds += MPI_Wtime() - t0;
    return GRAF_SUCCESS;
}

int train_parallel_any(train_parallel *p, int flag)
{
    if (!p->active || p->size == 1) return flag != 0;
    int local = flag != 0, any = local;
    if (MPI_Allreduce(&local, &any, 1, MPI_INT, MPI_LOR, MPI_COMM_WORLD) != MPI_SUCCESS) return 1;
    return any;
}

int train_parallel_end(train_parallel *p, int code)
{
    if (!p->active) return code;
    if (code && p->size > 1) MPI_Abort(MPI_COMM_WORLD, code);
    MPI_Finalize();
    p->active = 0;
    return code;
}

/* train_parallel.h — graf-cl train across processes (docs/mpi.md). One
 * implementation is compiled: train_mpi.c when meson found MPI (-Dmpi),
 * train_nompi.c otherwise (one process; refuses to run under mpirun with
 * several processes, so a run never silently trains N independent copies). */
#ifndef GRAF_CL_TRAIN_PARALLEL_H
#define GRAF_CL_TRAIN_PARALLEL_H

#include "graf_cl.h"

typedef struct train_parallel {
    int rank, size;      /* in the run; 0 and 1 for a single process */
    int local_rank;      /* among the processes of this machine (picks the device) */
    int active;          /* MPI was started here (and must be finished) */
    double mpi_seconds;  /* time spent in the all-reduce calls, summed (the caller resets it) */
    /* GRAF_CL_MPI_SPLIT_WAIT=1 (bench/bench_mpi.py): an MPI_Barrier before
     * each all-reduce, timed here, so mpi_seconds is the exchange alone and
     * wait_seconds the wait for the slowest rank. */
    int split_wait;
    double wait_seconds;
} train_parallel;

/* Starts MPI when mpirun (or another MPI launcher) started this process;
 * otherwise a single process. Non-zero (message in err) when started by a
 * launcher with several processes and graf-cl was built without MPI. */
int train_parallel_start(train_parallel *p, int *argc, char ***argv, char *err, size_t err_len);
/* graf_trainer_allreduce_fn: an in-place sum over the processes (user: p). */
graf_status train_parallel_allreduce(void *user, void *data, size_t count, graf_dtype dtype, char *err,
                                     size_t err_len);
/* Logical OR of flag over the processes (so they stop at the same iteration). */
int train_parallel_any(train_parallel *p, int flag);
/* Ends the run: MPI_Finalize when code is 0 or there is one process;
 * otherwise MPI_Abort(code), since the other processes may be waiting in
 * a collective that this one will never reach. Returns code. */
int train_parallel_end(train_parallel *p, int code);

#endif

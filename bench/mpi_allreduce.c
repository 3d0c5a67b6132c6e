/* mpi_allreduce — the exchange of bench/bench_mpi.py alone: the median and
 * best time of MPI_Allreduce(MPI_IN_PLACE, MPI_FLOAT, MPI_SUM) over a buffer
 * of N floats (GRAF's G + D: 3,313,540), each call after a barrier.
 *
 *     mpirun -np 2 build/bench/mpi_allreduce 3313540 [repeats 30]
 * prints one line: floats, ranks, median ms, best ms, GB/s (bytes/median). */
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    MPI_Init(&argc, &argv);
    int rank, size;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    long n = argc > 1 ? strtol(argv[1], NULL, 10) : 3313540;
    int repeats = argc > 2 ? atoi(argv[2]) : 30;
    if (n < 1 || n > 1L << 30 || repeats < 1) {
        if (!rank) fprintf(stderr, "usage: mpi_allreduce FLOATS (1 .. 2^30) [REPEATS >= 1]\n");
        MPI_Finalize();
        return 2;
    }
    float *buf = calloc((size_t)n, sizeof *buf);
    double *t = calloc((size_t)repeats, sizeof *t);
    if (!buf || !t) MPI_Abort(MPI_COMM_WORLD, 1);
    for (int i = 0; i < repeats; ++i) {
        MPI_Barrier(MPI_COMM_WORLD);
        double t0 = MPI_Wtime();
        MPI_Allreduce(MPI_IN_PLACE, buf, (int)n, MPI_FLOAT, MPI_SUM, MPI_COMM_WORLD);
        t[i] = MPI_Wtime() - t0;
    }
    qsort(t, (size_t)repeats, sizeof *t, by_value);
    double median = t[repeats / 2];
    if (!rank)
        printf("%ld floats, %d ranks: median %.3f ms, best %.3f ms, %.2f GB/s\n", n, size, 1e3 * median, 1e3 * t[0],
               4.0 * (double)n / median / 1e9);
    free(buf);
    free(t);
    MPI_Finalize();
    return 0;
}

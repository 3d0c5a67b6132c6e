/* test_train_shard.c — the data-parallel split (graf_trainer_shard_of,
 * docs/mpi.md): for every batch 1..32 and process count 1..batch the shards
 * are contiguous, in rank order, cover the batch exactly once, and differ
 * in size by at most one (the first batch % size ranks take the extra
 * image); a batch smaller than the process count, a bad rank and NULL
 * arguments are named errors. No device needed. */
#include "check.h"

#include <string.h>

int main(void)
{
    char err[512];
    for (size_t batch = 1; batch <= 32; ++batch) {
        for (int size = 1; size <= (int)batch; ++size) {
            size_t next = 0, smallest = batch, largest = 0;
            for (int rank = 0; rank < size; ++rank) {
                size_t first = 99, local = 99;
                CHECK_STATUS(graf_trainer_shard_of(batch, rank, size, &first, &local, err, sizeof err), GRAF_SUCCESS);
                CHECK(first == next);
                CHECK(local >= 1);
                CHECK((local == batch / (size_t)size + 1) == ((size_t)rank < batch % (size_t)size));
                next = first + local;
                if (local < smallest) smallest = local;
                if (local > largest) largest = local;
            }
            CHECK(next == batch);
            CHECK(largest - smallest <= 1);
        }
    }
    size_t first, local;
    err[0] = 0;
    CHECK_STATUS(graf_trainer_shard_of(2, 0, 3, &first, &local, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "training.batch_size 2") && strstr(err, "3 processes"));
    CHECK_STATUS(graf_trainer_shard_of(8, 4, 4, &first, &local, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "rank 4 of 4") != NULL);
    CHECK_STATUS(graf_trainer_shard_of(8, -1, 4, &first, &local, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_trainer_shard_of(8, 0, 0, &first, &local, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_trainer_shard_of(8, 0, 1, NULL, &local, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_trainer_set_shard(NULL, 0, 1, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
    graf_trainer_set_allreduce(NULL, NULL, NULL); /* a no-op, not a crash */
    if (check_failures) fprintf(stderr, "%d check(s) failed\n", check_failures);
    return check_failures ? 1 : 0;
}

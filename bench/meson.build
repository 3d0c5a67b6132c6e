# Benchmark programs (not installed); bench/bench_d_step.py drives d_step, bench/bench_chairs.py chairs_step.
executable('d_step', files('d_step.c'), dependencies: [graf_cl_dep, m_dep], install: false)
executable('chairs_step', files('chairs_step.c'), dependencies: [graf_cl_dep, m_dep], install: false)
# The all-reduce alone (bench/bench_mpi.py runs it when MPI was found).
if mpi_dep.found()
  executable('mpi_allreduce', files('mpi_allreduce.c'), dependencies: [mpi_dep], install: false)
endif

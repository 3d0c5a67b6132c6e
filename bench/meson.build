# Benchmark programs (not installed); bench/bench_d_step.py drives d_step.
executable('d_step', files('d_step.c'), dependencies: [graf_cl_dep, m_dep], install: false)

project('graf_cl', 'c', 'cpp',
  version: '0.1.0',
  license: 'MIT',
  meson_version: '>= 1.0.0',
  default_options: ['c_std=c11', 'cpp_std=c++17', 'warning_level=2', 'buildtype=debugoptimized',
                    'default_library=both'])

cc = meson.get_compiler('c')
add_project_arguments('-D_POSIX_C_SOURCE=200809L', '-DCL_TARGET_OPENCL_VERSION=120', language: 'c')
# OpenCL 1.2 entry points (clCreateCommandQueue) are what PoCL and every
# vendor driver still ship; the headers mark them deprecated from 2.0 on.
add_project_arguments('-DCL_USE_DEPRECATED_OPENCL_1_2_APIS', language: 'c')
add_project_arguments('-DCL_TARGET_OPENCL_VERSION=120', '-DCL_USE_DEPRECATED_OPENCL_1_2_APIS', language: 'cpp')

opencl_dep = dependency('OpenCL', required: true)
cjson_dep = dependency('libcjson', required: true)
yaml_dep = dependency('yaml-0.1', required: true)
# Images go through OpenImageIO behind a small C++ shim (host/src/io/image.cpp).
oiio_dep = dependency('OpenImageIO', required: true)
m_dep = cc.find_library('m', required: false)
python = find_program('python3')
fs = import('fs')

# Random123 (header-only, Debian: librandom123-dev) is compiled into the RNG
# kernels by the OpenCL compiler, so the library must find it at run time:
# this folder is baked in, and GRAF_CL_RANDOM123_DIR overrides it.
random123_dir = get_option('random123_dir')
if not fs.exists(random123_dir / 'Random123' / 'philox.h')
  error('Random123 not found in ' + random123_dir + ' (apt-get install librandom123-dev, or -Drandom123_dir=...)')
endif
add_project_arguments('-DGRAF_RANDOM123_DIR="' + random123_dir + '"', language: 'c')

# The kernel sources, installed as text (pygraf_cl builds these same bytes)
# and embedded in the library as byte arrays.
# One line per kernel family; tests/test_options.py checks none is missing.
kernel_files = files(
  'kernels/graf_common.clh',
  'kernels/activations.cl',
  'kernels/reduce.cl',
  'kernels/loss.cl',
  'kernels/optim.cl',
  'kernels/encoding.cl',
  'kernels/sampling.cl',
  'kernels/compositing.cl',
  'kernels/mlp.cl',
  'kernels/rng.cl',
  'kernels/poses.cl',
  'kernels/rays.cl',
  'kernels/patch.cl',
  'kernels/conv.cl',
  'kernels/norm.cl',
  'kernels/spectral_norm.cl',
  'kernels/scene.cl',
  'kernels/elementwise.cl',
  'kernels/augment.cl',
)
install_data(kernel_files, install_dir: get_option('datadir') / 'graf_cl' / 'kernels')

embedded_kernels_c = custom_target('embedded_kernels',
  input: kernel_files,
  output: 'embedded_kernels.c',
  command: [python, files('host/tools/embed_kernels.py'), '@OUTPUT@', '@INPUT@'])

# -Dfuzz=true: everything gets libFuzzer's coverage hooks (tests/fuzz/).
if get_option('fuzz')
  if cc.get_id() != 'clang' or not get_option('b_sanitize').contains('address')
    error('-Dfuzz=true needs CC=clang CXX=clang++ and -Db_sanitize=address,undefined')
  endif
  add_project_arguments('-fsanitize=fuzzer-no-link', language: ['c', 'cpp'])
endif

inc = include_directories('host/include', 'host/src')
# Runtime first, then one line per kernel family's host wrapper (ops/).
graf_cl_sources = files(
  'host/src/status.c',
  'host/src/context.c',
  'host/src/options.c',
  'host/src/program.c',
  'host/src/tensor.c',
  'host/src/launch.c',
  'host/src/io/files.c',
  'host/src/io/safetensors.c',
  'host/src/io/npy.c',
  'host/src/io/config.c',
  'host/src/io/image.cpp',
  'host/src/io/image_anim.cpp',
  'host/src/io/image_resize.cpp',
  'host/src/models/generator.c',
  'host/src/models/generator_forward.c',
  'host/src/models/generator_early_stop.c',
  'host/src/models/generator_config.c',
  'host/src/models/discriminator.c',
  'host/src/models/discriminator_config.c',
  'host/src/models/discriminator_forward.c',
  'host/src/models/discriminator_r1.c',
  'host/src/ops/elementwise.c',
  'host/src/ops/activations.c',
  'host/src/ops/reduce.c',
  'host/src/ops/loss.c',
  'host/src/ops/optim.c',
  'host/src/ops/encoding.c',
  'host/src/ops/sampling.c',
  'host/src/ops/compositing.c',
  'host/src/ops/mlp.c',
  'host/src/ops/linear_tuning.c',
  'host/src/schedule.c',
  'host/src/ops/rng.c',
  'host/src/ops/poses.c',
  'host/src/ops/rays.c',
  'host/src/ops/patch.c',
  'host/src/ops/conv.c',
  'host/src/ops/norm.c',
  'host/src/ops/spectral_norm.c',
  'host/src/ops/augment.c',
  'host/src/chairs/network.c',
  'host/src/chairs/forward.c',
  'host/src/chairs/loss.c',
  'host/src/chairs/data.c',
  'host/src/chairs/train_config.c',
  'host/src/chairs/trainer.c',
  'host/src/chairs/evaluate.c',
  'host/src/scene/scene.c',
  'host/src/scene/bvh.c',
  'host/src/scene/obj.c',
  'host/src/scene/chairs.c',
  'host/src/scene/settings.c',
  'host/src/scene/camera.c',
  'host/src/scene/render.c',
  'host/src/scene/dataset.c',
  'host/src/training/train_config.c',
  'host/src/training/image_folder.c',
  'host/src/training/trainer.c',
  'host/src/training/trainer_state.c',
  'host/src/training/trainer_parallel.c',
)

graf_cl_lib = both_libraries('graf_cl', graf_cl_sources, embedded_kernels_c,
  include_directories: inc,
  dependencies: [opencl_dep, cjson_dep, yaml_dep, oiio_dep, m_dep],
  c_args: ['-DGRAF_CL_BUILDING'],
  cpp_args: ['-DGRAF_CL_BUILDING'],
  gnu_symbol_visibility: 'hidden',
  version: meson.project_version(),
  install: true)

graf_cl_dep = declare_dependency(link_with: graf_cl_lib.get_shared_lib(),
  include_directories: include_directories('host/include'),
  dependencies: [opencl_dep])

install_headers('host/include/graf_cl.h')
install_subdir('host/include/graf_cl', install_dir: get_option('includedir'))

pkg = import('pkgconfig')
pkg.generate(graf_cl_lib.get_shared_lib(),
  name: 'graf_cl',
  filebase: 'graf_cl',
  description: 'GRAF and the chairs generator on OpenCL',
  requires: ['OpenCL'],
  requires_private: ['libcjson', 'yaml-0.1', 'OpenImageIO'],
  variables: ['kernel_dir=${prefix}/' + get_option('datadir') / 'graf_cl' / 'kernels'])

# MPI (docs/mpi.md) only in the command: the library's trainer takes an
# all-reduce hook and never links MPI; without MPI graf-cl trains one process.
mpi_dep = dependency('mpi', language: 'c', required: get_option('mpi'))
train_parallel_c = mpi_dep.found() ? files('host/graf-cl/train_mpi.c') : files('host/graf-cl/train_nompi.c')

graf_cl_exe = executable('graf-cl',
  # One line per subcommand (host/graf-cl/cmd_<name>.c).
  files(
    'host/graf-cl/main.c',
    'host/graf-cl/cmd_devices.c',
    'host/graf-cl/cmd_smoke.c',
    'host/graf-cl/cmd_options.c',
    'host/graf-cl/cmd_inspect.c',
    'host/graf-cl/cmd_render.c',
    'host/graf-cl/cmd_dataset.c',
    'host/graf-cl/cmd_chairs.c',
    'host/graf-cl/sample_images.c',
    'host/graf-cl/cmd_train.c',
    'host/graf-cl/cmd_sample.c',
  ) + train_parallel_c,
  dependencies: [graf_cl_dep, cjson_dep, m_dep, mpi_dep],
  install: true)

if get_option('examples')
  executable('relu_demo', files('examples/relu_demo.c'), dependencies: [graf_cl_dep])
  executable('render_demo', files('examples/render_demo.c'), dependencies: [graf_cl_dep, m_dep])
  executable('rotate_demo', files('examples/rotate_demo.c'), dependencies: [graf_cl_dep, m_dep])
endif

subdir('bench')
if get_option('tests')
  subdir('tests')
endif

# C tests (suite 'c') and the pytest suite (suite 'python').
c_test_env = environment()
c_test_env.set('POCL_KERNEL_CACHE', '1')
# Under meson a missing device or extension fails instead of skipping (check.h).
c_test_env.set('GRAF_CL_BUILD_DIR', meson.project_build_root())

# One line per C test (tests/c/<name>.c).
c_tests = [
  'test_runtime',
  'test_ops',
  'test_io',
  'test_config',
  'test_schedule',
  'test_cameras',
  'test_rendering',
  'test_scene',
  'test_conv',
  'test_mlp',
  'test_discriminator',
  'test_image_folder',
  'test_generator',
  'test_train_config',
  'test_train_shard',
  'test_image_anim',
]
foreach name : c_tests
  exe = executable(name, files('c' / name + '.c'),
    dependencies: [graf_cl_dep, m_dep, cjson_dep],
    include_directories: include_directories('c'))
  test(name, exe, suite: 'c', env: c_test_env, timeout: 300)
endforeach

subdir('fuzz')

# Helper programs the pytest suite drives (not tests themselves).
executable('generator_probe', files('c/generator_probe.c'), dependencies: [graf_cl_dep, m_dep])
executable('discriminator_probe', files('c/discriminator_probe.c'), dependencies: [graf_cl_dep, m_dep])
executable('image_folder_probe', files('c/image_folder_probe.c'), dependencies: [graf_cl_dep])
executable('chairs_probe', files('c/chairs_probe.c'), dependencies: [graf_cl_dep, m_dep])

if get_option('python_tests')
  pytest_env = environment()
  pytest_env.set('GRAF_CL_BUILD_DIR', meson.project_build_root())
  pytest_env.set('PYTHONPATH', meson.project_source_root())
  pytest_prog = find_program('python3')
  test('pytest', pytest_prog,
    args: ['-m', 'pytest', '-q', '-rs', '--junitxml=' + meson.project_build_root() / 'pytest-junit.xml',
           meson.current_source_dir()],
    suite: 'python', env: pytest_env, timeout: 3600,
    workdir: meson.project_source_root(), verbose: true)
endif

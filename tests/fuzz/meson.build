# One fuzz target per parser (tests/fuzz/README.md). Always built: each
# target under driver.c's main, replaying its regression corpus as a test
# (suite 'c', so CI also runs it under ASan+UBSan). With -Dfuzz=true (clang,
# -Db_sanitize=address,undefined): the same targets linked with libFuzzer.
fuzz_targets = ['safetensors', 'npy', 'config', 'scene', 'obj', 'image']
# lsan.supp names a leak inside OpenImageIO; suppressions match only full
# stacks through libstdc++, hence slow unwinding for the image target.
lsan_supp = 'suppressions=' + meson.current_source_dir() / 'lsan.supp'
foreach t : fuzz_targets
  fuzz_env = environment()
  fuzz_env.set('LSAN_OPTIONS', lsan_supp)
  if t == 'image'
    fuzz_env.set('ASAN_OPTIONS', 'detect_leaks=1:fast_unwind_on_malloc=0')
  endif
  exe = executable('fuzz_' + t + '_loop', files('fuzz_' + t + '.c', 'fuzz_common.c', 'driver.c'),
    dependencies: [graf_cl_dep])
  test('fuzz_' + t + '_corpus', exe, args: [meson.current_source_dir() / 'corpus' / t], suite: 'c',
    env: fuzz_env, timeout: 120)
  if get_option('fuzz')
    executable('fuzz_' + t, files('fuzz_' + t + '.c', 'fuzz_common.c'),
      dependencies: [graf_cl_dep], c_args: ['-fsanitize=fuzzer'], link_args: ['-fsanitize=fuzzer'])
  endif
endforeach

# tests/fuzz: libFuzzer targets (clang's -fsanitize=fuzzer), built only with -Dfuzz=true
# (scripts/test's build-fuzz, with ASan and UBSan). Each test replays the target's seed corpus
# (corpus/TARGET/, in the repository) and then fuzzes it for a few seconds from there; new
# inputs go to a temporary directory, never into the repository; the seed is fixed, so CI explores
# the same inputs each time (threads aside). `scripts/fuzz TARGET SECONDS`
# runs one target for longer. What each target checks besides the sanitizers is in its file.
fuzz_link = ['-fsanitize=fuzzer']
fuzz_env = environment()
fuzz_env.set('FESLA_PLUGIN_DIR', meson.project_build_root() / 'drivers')
fuzz_env.set('UBSAN_OPTIONS', 'halt_on_error=1:print_stacktrace=1')
fuzz_env.set('ASAN_OPTIONS', 'detect_leaks=1:allocator_may_return_null=1')
fuzz_runner = files('run-fuzz')
pi_inc = include_directories('../../drivers/pi-gcs')
fuzz_targets = {
  'pattern': executable('fuzz-pattern', 'fuzz-pattern.c', dependencies: patterns_dep,
    link_args: fuzz_link),
  'config': executable('fuzz-config', 'fuzz-config.c', dependencies: feslad_core_dep,
    link_args: fuzz_link),
  'request': executable('fuzz-request', 'fuzz-request.c', dependencies: feslad_core_dep,
    link_args: fuzz_link),
  'gcs': executable('fuzz-gcs', 'fuzz-gcs.c', include_directories: pi_inc,
    dependencies: [driver_util_dep, libm], link_args: fuzz_link),
  'sc10': executable('fuzz-sc10', 'fuzz-sc10.c', '../../drivers/options.c',
    '../../drivers/deadman.c', include_directories: driver_inc,
    dependencies: dependency('threads'), link_args: fuzz_link),
  'uniblitz': executable('fuzz-uniblitz', 'fuzz-uniblitz.c', '../../drivers/options.c',
    '../../drivers/deadman.c', include_directories: driver_inc,
    dependencies: dependency('threads'), link_args: fuzz_link),
}
fuzz_seconds = get_option('fuzz_seconds')
foreach name, exe : fuzz_targets
  test(name, fuzz_runner,
    args: [exe, meson.current_source_dir() / 'corpus' / name, fuzz_seconds.to_string(), '-seed=1'],
    suite: 'fuzz', env: fuzz_env, depends: sim_module, timeout: 600, is_parallel: false)
endforeach

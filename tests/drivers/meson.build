# Drivers: the ABI frozen, the loader's refusals, and each simulated device measured
# against the clock, against the stage model, and against its documented noise model.
bad_abi = shared_module('fesla-bad-abi', 'bad-abi.c', name_prefix: '',
  include_directories: driver_inc, gnu_symbol_visibility: 'hidden')
no_entry = shared_module('fesla-no-entry', 'no-entry.c', name_prefix: '',
  gnu_symbol_visibility: 'hidden')
drivers_env = test_env
drivers_env.set('FESLA_PLUGIN_DIR', meson.project_build_root() / 'drivers')
drivers_env.set('FESLA_TEST_MODULES', meson.current_build_dir())

test('abi', executable('test-abi', 'test-abi.c', dependencies: [driver_util_dep, cmocka]),
  suite: 'drivers', env: drivers_env)
test('portlock', executable('test-portlock', 'test-portlock.c',
    dependencies: [driver_util_dep, cmocka, dependency('threads')]),
  suite: 'drivers', env: drivers_env)
test('serial', executable('test-serial', 'test-serial.c', dependencies: [driver_util_dep, cmocka]),
  suite: 'drivers', env: drivers_env)
test('loader', executable('test-loader', 'test-loader.c', dependencies: [loader_dep, cmocka]),
  suite: 'drivers', env: drivers_env, depends: [sim_module, bad_abi, no_entry])
foreach t : ['sim-stage', 'sim-shutter', 'sim-gate', 'sim-camera', 'sim-plan', 'sim-identify',
           'sim-twin']
  test(t, executable('test-' + t, 'test-' + t + '.c', include_directories: devtest_inc,
      dependencies: [loader_dep, patterns_dep, twin_dep, cmocka, libm, dependency('threads')]),
    suite: 'drivers', env: drivers_env, depends: sim_module, timeout: 120)
endforeach
test('feslad-drivers', python, args: files('test_feslad_drivers.py'), suite: 'drivers',
  env: drivers_env, depends: [feslad, sim_module, bad_abi, no_entry])

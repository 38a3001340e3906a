# Daemon: its command line and configuration, and the pieces that do the arithmetic of a cut
# (pulse reconstruction, calibration) tested on their own.
daemon_inc = include_directories('../../daemon')
test('delivery', executable('test-delivery', 'test-delivery.c',
    '../../daemon/delivery.c', '../../daemon/calibration.c',
    include_directories: daemon_inc,
    dependencies: [patterns_dep, driver_util_dep, jansson, cmocka]),
  suite: 'daemon', env: test_env)
test('feslad-cli', python, args: files('test_cli.py'), suite: 'daemon', env: test_env,
  depends: [feslad, sim_module], timeout: 120)
test('trail', executable('test-trail', 'test-trail.c', '../../daemon/trail.c',
    include_directories: daemon_inc, dependencies: [cmocka, libm, dependency('threads')]),
  suite: 'daemon', env: test_env)
test('shape', python, args: files('test_shape.py'), suite: 'daemon', env: test_env)
# The commands and protocol steps, on a whole daemon in-process (test-commands.c).
commands_env = test_env
commands_env.set('FESLA_PLUGIN_DIR', meson.project_build_root() / 'drivers')
test('commands', executable('test-commands', 'test-commands.c',
    dependencies: [feslad_core_dep, cmocka]),
  suite: 'daemon', env: commands_env, depends: [sim_module], timeout: 300, is_parallel: false)
# Image registration for calibration.run, at the edges of its sizes (under ASan in scripts/test).
test('register', executable('test-register', 'test-register.c', '../../daemon/register.c',
    include_directories: daemon_inc, dependencies: [cmocka, libm]),
  suite: 'daemon', env: test_env)
# Paths inside data_dir against a directory swapped for a link, and running out of descriptors.
test('datapath', executable('test-datapath', 'test-datapath.c', '../../daemon/datapath.c',
    '../../daemon/readfile.c', include_directories: daemon_inc,
    dependencies: [cmocka, dependency('threads')]),
  suite: 'daemon', env: test_env)

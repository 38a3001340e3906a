# Hardware: the real drivers (pi-gcs, uniblitz, sc10, aravis) through their real code paths,
# against wire-level emulators on pseudo-terminals and loopback TCP, and the daemon on top.
hardware_env = test_env
hardware_env.set('FESLA_PLUGIN_DIR', meson.project_build_root() / 'drivers')
hardware_env.set('SHUTTER_EMU', shutter_emu.full_path())
hardware_env.set('GCS_EMU', gcs_emu.full_path())

test('shutters', executable('test-shutters', 'test-shutters.c',
    dependencies: [loader_dep, cmocka]),
  suite: 'hardware', env: hardware_env, depends: [uniblitz_module, sc10_module, shutter_emu],
  timeout: 120)

test('hw-cut', python, args: files('test_hw_cut.py'), suite: 'hardware', env: hardware_env,
  depends: [feslad, sim_module, pi_gcs_module, uniblitz_module, sc10_module, gcs_emu, shutter_emu],
  timeout: 300, is_parallel: false)

# Hardware: the real drivers (pi-gcs, uniblitz, sc10, aravis) through their real code paths,
# against wire-level emulators on pseudo-terminals and loopback TCP, and the daemon on top.
hardware_env = test_env
hardware_env.set('FESLA_PLUGIN_DIR', meson.project_build_root() / 'drivers')
hardware_env.set('SHUTTER_EMU', shutter_emu.full_path())
hardware_env.set('GCS_EMU', gcs_emu.full_path())
hardware_env.set('FESLA_BUILD_ROOT', meson.project_build_root())
hardware_env.set('FESLA_PREFIX', get_option('prefix'))
arv_fake = find_program('arv-fake-gv-camera-0.8', required: false)
hardware_deps = [feslad, sim_module, pi_gcs_module, uniblitz_module, sc10_module, gcs_emu, shutter_emu]
if aravis_dep.found() and arv_fake.found()
  hardware_env.set('ARV_FAKE', arv_fake.full_path())
  hardware_deps += aravis_module
endif

test('shutters', executable('test-shutters', 'test-shutters.c', include_directories: devtest_inc,
    dependencies: [loader_dep, cmocka, libm]),
  suite: 'hardware', env: hardware_env, depends: [uniblitz_module, sc10_module, shutter_emu],
  timeout: 120)

test('pi-gcs', executable('test-pi-gcs', 'test-pi-gcs.c', include_directories: devtest_inc,
    dependencies: [loader_dep, cmocka, libm]),
  suite: 'hardware', env: hardware_env, depends: [pi_gcs_module, gcs_emu], timeout: 120)

test('pi-identify', executable('test-pi-identify', 'test-pi-identify.c', include_directories: devtest_inc,
    dependencies: [loader_dep, patterns_dep, cmocka, libm]),
  suite: 'hardware', env: hardware_env, depends: [pi_gcs_module, gcs_emu], timeout: 180)

test('hw-cut', python, args: files('test_hw_cut.py'), suite: 'hardware', env: hardware_env,
  depends: hardware_deps, timeout: 300, is_parallel: false)

# what `meson install` deploys: the unit under systemd-analyze verify, users, dirs, udev rules
test('install', python, args: files('test_install.py'), suite: 'hardware', env: hardware_env,
  depends: hardware_deps + [feslactl], timeout: 300, is_parallel: false)

# aravis against Debian's fake GigE Vision camera; skipped (exit 77) with the reason when the
# module or the fake camera is not there, never silently passed.
if aravis_dep.found() and arv_fake.found()
  test('aravis', executable('test-aravis', 'test-aravis.c', include_directories: devtest_inc,
    dependencies: [loader_dep, cmocka, libm]),
    suite: 'hardware', env: hardware_env, depends: [aravis_module], timeout: 180, is_parallel: false)
else
  test('aravis', python, args: ['-c', 'print("skipped: libaravis-dev or aravis-tools (arv-fake-gv-camera-0.8) is not installed"); raise SystemExit(77)'],
    suite: 'hardware')
endif

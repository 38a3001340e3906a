# View: fesla-view end to end in headless Chromium (Debian's chromium, chromium-driver and
# python3-selenium) against feslad --sim; screenshots go to meson-logs/view/.
view_env = test_env
view_env.set('FESLACTL', feslactl.full_path())
view_env.set('FESLA_BUILD_ROOT', meson.project_build_root())
test('view', python, args: files('test_view.py'), suite: 'view', env: view_env,
  depends: [feslad, feslactl, sim_module], timeout: 900, is_parallel: false)

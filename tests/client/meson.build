# Client: feslactl and the Python package against a live feslad, and the shipped protocols.
client_env = test_env
client_env.set('FESLACTL', feslactl.full_path())
client_env.set('FESLA_BUILD_ROOT', meson.project_build_root())
foreach t : ['feslactl', 'python', 'man', 'calibration', 'identify', 'analysis']
  test(t, python, args: files('test_' + t + '.py'), suite: 'client', env: client_env,
    depends: [feslad, feslactl, sim_module, fesla_plan], timeout: 300, is_parallel: false)
endforeach

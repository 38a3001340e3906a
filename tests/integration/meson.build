# Integration: a real feslad --sim on temporary ipc:// endpoints, driven over its sockets.
read_run = executable('read-run', 'read-run.c',
  dependencies: [dependency('hdf5', language: 'c'), dependency('libtiff-4')])
integration_env = test_env
integration_env.set('FESLA_READ_RUN', read_run.full_path())
integration_env.set('FESLACTL', feslactl.full_path())
foreach t : ['api', 'cut', 'auth', 'storage', 'protocol', 'identify', 'bounds', 'track', 'trigger', 'files', 'anchor_angle', 'live', 'protocol_params']
  test(t, python, args: files('test_' + t + '.py'), suite: 'integration', env: integration_env,
    depends: [feslad, feslactl, sim_module, read_run], timeout: 300, is_parallel: false)
endforeach

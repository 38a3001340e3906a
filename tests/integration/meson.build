# Integration: a real feslad --sim on temporary ipc:// endpoints, driven over its sockets.
integration_env = test_env
foreach t : ['api', 'cut', 'auth']
  test(t, python, args: files('test_' + t + '.py'), suite: 'integration', env: integration_env,
    depends: [feslad, sim_module], timeout: 300, is_parallel: false)
endforeach

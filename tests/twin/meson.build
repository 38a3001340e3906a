# The digital twin: the model against the paper's analytic results, its convergence, cuts, and
# the fesla-twin CLI.
test_twin = executable('test-twin', 'test-twin.c', dependencies: [twin_dep, cmocka])
test('model', test_twin, suite: 'twin', env: test_env, timeout: 600)
test('cli', python, args: files('test_cli.py'), suite: 'twin', env: test_env,
  depends: fesla_twin, timeout: 300)

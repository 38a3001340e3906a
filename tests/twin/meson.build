# The digital twin: the model against the paper's analytic results, its convergence, cuts.
test_twin = executable('test-twin', 'test-twin.c', dependencies: [twin_dep, cmocka])
test('model', test_twin, suite: 'twin', env: test_env, timeout: 600)

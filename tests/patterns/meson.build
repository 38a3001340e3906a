# The planner: pattern parsing, geometry, kinematics, whole plans, the fesla-plan CLI, and every
# example pattern judged by an independent implementation on nominal and off-model stages.
foreach t : ['pattern', 'geometry', 'kinematics', 'plan', 'model']
  exe = executable('test-' + t, 'test-' + t + '.c',
    dependencies: [patterns_dep, cmocka])
  test(t, exe, suite: 'patterns', env: test_env, timeout: 300)
endforeach

test('cli', python, args: files('test_cli.py'), suite: 'patterns', env: test_env,
  depends: fesla_plan, timeout: 300)
judge_test = files('test_judge.py')
test('judge-self-check', python,
  args: [judge_test, '--judge-self-check', examples_dir / 'arc_front_Tm.json'],
  suite: 'patterns', env: test_env, depends: fesla_plan, timeout: 300)
foreach p : ['arc_above_Tp', 'arc_front_Tm', 'cup_open_posterior', 'cup_open_transverse',
             'cylinder_open_y', 'double_plane_yz', 'plane_keep_out', 'plane_xz_below',
             'plane_yz_posterior', 'pnc_plane_oblique', 'semicircle_anterior']
  test('judge-' + p, python, args: [judge_test, examples_dir / p + '.json'],
    suite: 'patterns', env: test_env, depends: fesla_plan, timeout: 600)
endforeach
# generated patterns: each refused by name or judged complete at the box's corners (#11), and
# the failures found so far, shrunk, as regression cases
generate = files('generate.py')
foreach seed : ['1', '2', '3']
  test('generated-' + seed, python, args: [generate, '--count', '100', '--seed', seed],
    suite: 'patterns', env: test_env, depends: fesla_plan, timeout: 1800)
endforeach
regressions = files(
    'regressions/arc_keep_out_far_and_on.json',
    'regressions/arc_thinner_than_grid.json',
    'regressions/cylinder_keep_out_rim.json',
    'regressions/marginal_arc.json',
    'regressions/multi_own_spots.json',
    'regressions/plane_flat_jerk.json',
    'regressions/plane_keep_out_slivers.json',
    'regressions/plane_narrow_oblique.json',
    'regressions/thin_arc_through_keep_out.json')
test('regressions', python, args: [generate, '--case', regressions],
  suite: 'patterns', env: test_env, depends: fesla_plan, timeout: 600)
test('judge-orientations', python, args: [judge_test, '--orientations'],
  suite: 'patterns', env: test_env, depends: fesla_plan, timeout: 600)
# stage identification (patterns/fesla-identify.h): fits on stages the fit has never seen
test('identify', executable('test-identify', 'test-identify.c', dependencies: [patterns_dep, cmocka]),
  suite: 'patterns', env: test_env, timeout: 300)

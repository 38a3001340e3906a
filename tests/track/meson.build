# The tracker: spots against the sim camera's own rendering of the twin, oscillation fits
# against waveforms with known events (test-track.c); the tracker in a running daemon
# (test_track.py, tests/integration); its speed in tests/bench/track.c.
track_test_src = files('../../daemon/track_spot.c', '../../daemon/track_osc.c',
  '../../drivers/sim/specimen.c', '../../drivers/sim/emccd.c', '../../drivers/sim/world.c',
  '../../drivers/sim/draw.c', '../../drivers/sim/twin_embryo.c') + sim_truth_src
track_test_inc = [driver_inc, include_directories('../../drivers/sim', '../../daemon', '.')]
track_test_deps = [patterns_dep, driver_util_dep, twin_dep, dependency('threads'), libm]
test('track', executable('test-track', 'test-track.c', track_test_src,
    include_directories: track_test_inc, dependencies: track_test_deps + [cmocka]),
  suite: 'track', env: test_env, timeout: 300)

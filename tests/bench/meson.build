# Benchmarks: built with the tree, run by hand (never as timed tests).
bench_plan = executable('plan', 'plan.c', dependencies: patterns_dep)
bench_sim_camera = executable('sim-camera', 'sim-camera.c',
  '../../drivers/sim/specimen.c', '../../drivers/sim/emccd.c', '../../drivers/sim/world.c',
  include_directories: [driver_inc, include_directories('../../drivers/sim')],
  dependencies: [patterns_dep, driver_util_dep, dependency('threads')])

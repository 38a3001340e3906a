# The sim module: every device kind, sharing one simulated instrument. truth.c (the stage's
# true physics) is also built into the GCS emulator.
sim_truth_src = files('truth.c')
sim_module = shared_module('fesla-sim',
  'sim.c', 'world.c', sim_truth_src, 'stage.c', 'shutter.c', 'gate.c', 'camera.c', 'specimen.c', 'emccd.c',
  'draw.c', 'twin_embryo.c',
  name_prefix: '',
  include_directories: driver_inc,
  dependencies: [driver_util_dep, patterns_dep, twin_dep, dependency('threads')],
  gnu_symbol_visibility: 'hidden',
  install: true,
  install_dir: plugin_dir)

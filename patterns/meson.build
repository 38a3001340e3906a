# patterns/: the pure planner library and the fesla-plan CLI (DESIGN §4).
patterns_src = files(
  'pattern.c',
  'surface.c',
  'model.c',
  'shaper.c',
  'profile.c',
  'septic.c',
  'traj.c',
  'raster.c',
  'plan.c',
  'coverage.c',
  'verify.c',
  'placement.c',
  'evaluate.c',
  'excite.c',
  'identify.c',
  'idmodel.c',
)
patterns_inc = include_directories('.')
patterns_lib = static_library('fesla-patterns', patterns_src,
  dependencies: [libm, jansson],
  include_directories: patterns_inc)
patterns_dep = declare_dependency(link_with: patterns_lib,
  include_directories: patterns_inc,
  dependencies: [libm, jansson])

model_dir = get_option('prefix') / get_option('datadir') / 'fesla' / 'models'
fesla_plan = executable('fesla-plan', 'fesla-plan.c',
  dependencies: patterns_dep,
  c_args: '-DFESLA_MODEL_DIR="@0@"'.format(model_dir),
  install: true)
install_data('models/p545.json', install_dir: model_dir)

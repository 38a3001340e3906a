# twin/: the digital-twin embryo (the paper's coarse-grained cortical-pulling model) as a pure
# library, and the fesla-twin CLI (docs/twin.md).
twin_src = files('params.c', 'linear.c', 'model.c', 'sever.c', 'measure.c')
twin_inc = include_directories('.')
twin_lib = static_library('fesla-twin', twin_src,
  dependencies: [libm],
  include_directories: twin_inc)
twin_dep = declare_dependency(link_with: twin_lib,
  include_directories: twin_inc,
  dependencies: [libm])

fesla_twin = executable('fesla-twin', 'fesla-twin.c',
  dependencies: [twin_dep, jansson],
  install: true)

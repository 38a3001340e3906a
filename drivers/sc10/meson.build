# The sc10 module: Thorlabs SC10 shutter controllers on RS-232.
sc10_module = shared_module('fesla-sc10', 'sc10.c',
  name_prefix: '',
  include_directories: driver_inc,
  dependencies: [driver_util_dep],
  gnu_symbol_visibility: 'hidden',
  install: true,
  install_dir: plugin_dir)

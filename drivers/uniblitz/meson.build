# The uniblitz module: Uniblitz VMM-D1/D3 shutter controllers on RS-232.
uniblitz_module = shared_module('fesla-uniblitz', 'uniblitz.c',
  name_prefix: '',
  include_directories: driver_inc,
  dependencies: [driver_util_dep],
  gnu_symbol_visibility: 'hidden',
  install: true,
  install_dir: plugin_dir)

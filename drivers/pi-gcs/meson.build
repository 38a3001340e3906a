# The pi-gcs module: PI GCS 2.0 controllers over TCP, RS-232 (termios) or USB (libusb).
pi_gcs_module = shared_module('fesla-pi-gcs',
  'module.c', 'stage.c', 'gate.c', 'gcs.c', 'link_tcp.c', 'link_serial.c', 'link_usb.c',
  name_prefix: '',
  include_directories: driver_inc,
  dependencies: [driver_util_dep, dependency('libusb-1.0'),
                 dependency('threads'), libm],
  gnu_symbol_visibility: 'hidden',
  install: true,
  install_dir: plugin_dir)

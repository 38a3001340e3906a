# drivers/: the ABI header, the host's loader, option parsing shared with modules, and one
# folder per driver family, each built as a loadable module fesla-NAME.so.
driver_inc = include_directories('.')
# options.c: option tables; serial.c: serial ports (libserialport, termios for ptys) and timed
# fd I/O; deadman.c: a software dead-man lease for shutters without one.
libserialport = dependency('libserialport')
driver_util = static_library('fesla-driver-util', 'options.c', 'serial.c', 'deadman.c',
  include_directories: driver_inc, pic: true, dependencies: [dependency('threads'), libserialport])
driver_util_dep = declare_dependency(link_with: driver_util, include_directories: driver_inc,
  dependencies: [dependency('threads'), libserialport])

plugin_dir = get_option('prefix') / get_option('libdir') / 'fesla' / 'drivers'
build_plugin_dir = meson.current_build_dir()
loader_lib = static_library('fesla-loader', 'loader.c',
  include_directories: driver_inc,
  link_with: driver_util,
  c_args: ['-DFESLA_PLUGIN_DIR="@0@"'.format(plugin_dir),
           '-DFESLA_BUILD_PLUGIN_DIR="@0@"'.format(build_plugin_dir),
           '-DFESLA_BUILD_ROOT="@0@"'.format(meson.project_build_root())],
  dependencies: cc.find_library('dl', required: false))
loader_dep = declare_dependency(link_with: loader_lib, include_directories: driver_inc,
  dependencies: [driver_util_dep, cc.find_library('dl', required: false)])

subdir('sim')
subdir('pi-gcs')
subdir('uniblitz')
subdir('sc10')
subdir('aravis')

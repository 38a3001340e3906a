project('fesla', 'c',
  version: '0.1.0',
  license: 'MIT',
  meson_version: '>= 0.63',
  default_options: ['c_std=c17', 'warning_level=2', 'buildtype=debugoptimized'])

cc = meson.get_compiler('c')
libm = cc.find_library('m', required: false)
jansson = dependency('jansson')

add_project_arguments('-D_GNU_SOURCE', language: 'c')
# -Dfuzz=true (clang only): every library gets libFuzzer's coverage; tests/fuzz links the engine.
if get_option('fuzz')
  if cc.get_id() != 'clang'
    error('-Dfuzz=true needs clang (CC=clang meson setup ...)')
  endif
  add_project_arguments('-fsanitize=fuzzer-no-link', language: 'c')
endif

subdir('patterns')
subdir('twin')
subdir('drivers')
subdir('daemon')
subdir('client')
subdir('view')
subdir('systemd')
subdir('udev')
subdir('docs/man')
subdir('tests')

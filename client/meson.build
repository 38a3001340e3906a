# client/: libfesla-client (installed, with a header and fesla-client.pc), feslactl, the Python
# package and the shipped protocols.
client_inc = include_directories('.')
client_lib = library('fesla-client', 'client.c',
  dependencies: [dependency('libzmq'), jansson],
  version: '1.0.0', soversion: '1', install: true)
client_dep = declare_dependency(link_with: client_lib, include_directories: client_inc,
  dependencies: [dependency('libzmq'), jansson])
install_headers('fesla-client.h')
pkg = import('pkgconfig')
pkg.generate(client_lib, name: 'fesla-client', filebase: 'fesla-client',
  description: 'Talk to feslad, the fesla laser ablation microscope daemon (API v1)',
  requires: ['libzmq', 'jansson'])
feslactl = executable('feslactl', 'feslactl.c', 'params.c', dependencies: [client_dep, libm], install: true)
protocol_files = files(
  'protocols/fig1e_arc_oscillation.json',
  'protocols/fig2a_open_cylinder.json',
  'protocols/fig4a_metaphase_plane.json',
  'protocols/fig4b_double_plane.json',
  'protocols/fig4c_cup.json',
  'protocols/fig5a_pnc_plane.json',
)
install_data(protocol_files, install_dir: get_option('datadir') / 'fesla' / 'protocols')
py_inst = import('python').find_installation('python3', required: false)
if py_inst.found()
  py_inst.install_sources(['python/fesla/__init__.py', 'python/fesla/draw.py', 'python/fesla/calibration.py', 'python/fesla/analysis.py'], subdir: 'fesla')
endif

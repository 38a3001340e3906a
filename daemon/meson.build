# daemon/: feslad, the control thread and the threads it starts (see feslad.h).
zmq = dependency('libzmq')
systemd = dependency('libsystemd')
threads = dependency('threads')
feslad_src = files(
  'feslad.c',
  'daemon.c',
  'request.c',
  'bus.c',
  'pending.c',
  'jobs.c',
  'subsystem.c',
  'server.c',
  'supervisor.c',
  'cmd_info.c',
  'cmd_motion.c',
  'cuts.c',
  'auth.c',
  'config.c',
  'calibration.c',
  'instrument.c',
  'trail.c',
  'planner.c',
  'motion.c',
  'cut.c',
  'delivery.c',
  'session.c',
  'protocol.c',
  'acquire.c',
  'store_hdf5.c',
  'store_tiff.c',
  'log.c',
)
hdf5 = dependency('hdf5', language: 'c')
libtiff = dependency('libtiff-4')
zlib = dependency('zlib')
feslad = executable('feslad', feslad_src,
  dependencies: [loader_dep, patterns_dep, zmq, systemd, jansson, threads, libm, hdf5, libtiff, zlib],
  c_args: '-DFESLA_VERSION="@0@"'.format(meson.project_version()),
  install: true, install_dir: get_option('sbindir'))

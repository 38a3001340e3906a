# daemon/: feslad, the control thread and the threads it starts (see feslad.h). Everything but
# main() is a library linked whole (its subsystems register themselves from constructors), so
# that the C unit tests and fuzzers in tests/ drive the same daemon in-process.
zmq = dependency('libzmq')
systemd = dependency('libsystemd')
threads = dependency('threads')
hdf5 = dependency('hdf5', language: 'c')
libtiff = dependency('libtiff-4')
zlib = dependency('zlib')
feslad_core_src = files(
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
  'watchdog.c',
  'model_check.c',
  'identify.c',
  'cmd_identify.c',
  'calibrate.c',
  'cmd_calibrate.c',
  'register.c',
  'outline.c',
  'delivery.c',
  'readfile.c',
  'datapath.c',
  'session.c',
  'tracker.c',
  'trigger.c',
  'live.c',
  'live_thread.c',
  'live_image.c',
  'track_thread.c',
  'track_spot.c',
  'track_osc.c',
  'protocol.c',
  'protocol_params.c',
  'acquire.c',
  'store_hdf5.c',
  'store_tiff.c',
  'log.c',
)
feslad_deps = [loader_dep, patterns_dep, zmq, systemd, jansson, threads, libm, hdf5, libtiff, zlib]
feslad_version_arg = '-DFESLA_VERSION="@0@"'.format(meson.project_version())
feslad_core = static_library('feslad-core', feslad_core_src,
  dependencies: feslad_deps, c_args: feslad_version_arg)
feslad_core_dep = declare_dependency(link_whole: feslad_core, dependencies: feslad_deps,
  include_directories: include_directories('.'))
feslad = executable('feslad', 'feslad.c',
  dependencies: feslad_core_dep,
  c_args: feslad_version_arg,
  install: true, install_dir: get_option('sbindir'))

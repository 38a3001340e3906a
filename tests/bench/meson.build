# Benchmarks: built with the tree, run by hand (never as timed tests).
bench_plan = executable('plan', 'plan.c', dependencies: patterns_dep)
bench_sim_camera = executable('sim-camera', 'sim-camera.c',
  '../../drivers/sim/specimen.c', '../../drivers/sim/emccd.c', '../../drivers/sim/world.c',
  '../../drivers/sim/draw.c', '../../drivers/sim/twin_embryo.c', sim_truth_src,
  include_directories: [driver_inc, include_directories('../../drivers/sim')],
  dependencies: [patterns_dep, driver_util_dep, twin_dep, dependency('threads')])
bench_storage = executable('storage', 'storage.c', '../../daemon/store_hdf5.c',
  '../../daemon/store_tiff.c', include_directories: include_directories('../../daemon'),
  dependencies: [dependency('hdf5', language: 'c'), dependency('libtiff-4'), dependency('zlib')])
bench_latency = executable('latency', 'latency.c', 'simd.c',
  dependencies: [dependency('libzmq'), jansson, dependency('threads')])
# stage identification: which excitation identifies best, through the sim driver's ABI
bench_identify_excite = executable('identify-excite', 'identify-excite.c',
  include_directories: devtest_inc, dependencies: [loader_dep, patterns_dep, libm])
bench_twin = executable('twin', 'twin.c', dependencies: twin_dep)
# 50 clients and 10 slow subscribers: status latency beside libzmq's echo floor, RSS over time
bench_load = executable('load', 'load.c', 'simd.c',
  dependencies: [dependency('libzmq'), jansson, dependency('threads')])
# the tracker per frame against the twin's truth (tests/track/frames.h)
bench_track = executable('track', 'track.c', track_test_src,
  include_directories: track_test_inc + [include_directories('../track')],
  dependencies: track_test_deps)

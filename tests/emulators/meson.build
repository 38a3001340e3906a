# Wire-level emulators: the real drivers talk to these through their real code path.
gcs_emu = executable('gcs-emu', 'gcs-emu.c', sim_truth_src,
  include_directories: include_directories('../../drivers/sim'),
  dependencies: [patterns_dep, driver_util_dep, libm])
shutter_emu = executable('shutter-emu', 'shutter-emu.c')

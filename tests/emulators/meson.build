# Wire-level emulators: the real drivers talk to these through their real code path.
gcs_emu = executable('gcs-emu', 'gcs-emu.c', dependencies: [patterns_dep, libm])
shutter_emu = executable('shutter-emu', 'shutter-emu.c')

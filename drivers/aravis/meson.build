# The aravis module: GenICam cameras (GigE Vision, USB3 Vision). Optional: built when Debian's
# libaravis-dev is installed; without it fesla has the sim camera only.
aravis_dep = dependency('aravis-0.8', required: false)
if aravis_dep.found()
  aravis_module = shared_module('fesla-aravis', 'aravis.c',
    name_prefix: '',
    include_directories: driver_inc,
    dependencies: [driver_util_dep, aravis_dep, libm],
    gnu_symbol_visibility: 'hidden',
    install: true,
    install_dir: plugin_dir)
endif

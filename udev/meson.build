# udev/: rules giving group fesla the stage, shutter and camera under stable /dev/fesla/ names.
install_data('70-fesla.rules', install_dir: get_option('prefix') / 'lib' / 'udev' / 'rules.d')

# systemd/: the unit, the system user and the runtime directories, and an example config.
# Installed under the prefix's lib/ (systemd searches /usr/local/lib/... as well as /usr/lib/...).
unit_conf = configuration_data()
unit_conf.set('SBINDIR', get_option('prefix') / get_option('sbindir'))
unit_conf.set('DATADIR', get_option('prefix') / get_option('datadir'))
configure_file(input: 'feslad.service.in', output: 'feslad.service', configuration: unit_conf,
  install: true, install_dir: get_option('prefix') / 'lib' / 'systemd' / 'system')
install_data('fesla.sysusers', rename: 'fesla.conf',
  install_dir: get_option('prefix') / 'lib' / 'sysusers.d')
install_data('fesla.tmpfiles', rename: 'fesla.conf',
  install_dir: get_option('prefix') / 'lib' / 'tmpfiles.d')
install_data('feslad.conf.example', install_dir: get_option('datadir') / 'fesla')

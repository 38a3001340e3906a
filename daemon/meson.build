# daemon/: feslad.
feslad = executable('feslad', 'feslad.c', dependencies: loader_dep, install: true,
  install_dir: get_option('sbindir'))

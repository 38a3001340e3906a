# view/: fesla-view, the browser live view (Python with python3-zmq and the standard library;
# it imports the fesla package installed from client/python).
install_data('fesla-view', install_dir: get_option('bindir'), install_mode: 'rwxr-xr-x')
install_data('static/index.html', 'static/view.js', 'static/view.css',
  install_dir: get_option('datadir') / 'fesla' / 'view')

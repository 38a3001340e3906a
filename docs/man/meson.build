# docs/man: the manual pages of the three programs, installed by `meson install`.
install_man('feslad.8', 'feslactl.1', 'fesla-plan.1')

# tests/: one folder per part of the tree; suites are named after the folders, so
# `meson test --suite patterns` runs exactly the planner's tests.
python = find_program('/usr/bin/python3', 'python3')
examples_dir = meson.project_source_root() / 'patterns' / 'examples'
test_env = environment()
test_env.set('FESLA_EXAMPLES', examples_dir)
test_env.set('FESLA_PLAN', fesla_plan.full_path())
test_env.set('FESLA_TWIN', fesla_twin.full_path())
test_env.set('FESLAD', feslad.full_path())
test_env.set('PYTHONDONTWRITEBYTECODE', '1')
devtest_inc = include_directories('.') # devtest.h: devices through the loader, for C tests

# A fuzzing build (-Dfuzz=true, scripts/test's build-fuzz) has only the fuzz suite.
if get_option('fuzz')
  subdir('fuzz')
  subdir_done()
endif
cmocka = dependency('cmocka')

subdir('emulators')
subdir('patterns')
subdir('twin')
subdir('drivers')
subdir('daemon')
subdir('track')
subdir('integration')
subdir('client')
subdir('view')
subdir('soak')
subdir('hardware')
subdir('bench')

# Soak: seeded random fault trials against a real feslad on the sim, judged from the picker's
# own pulse log (soak.py). CI runs 100 trials (every kind at least five times); the benchmark
# runs 10 000 and prints the table per fault: `meson test -C BUILD --benchmark soak-bench` or
# `FESLAD=BUILD/daemon/feslad python3 tests/soak/soak.py --trials 10000 --bench`.
test('soak', python, args: [files('soak.py'), '--trials', '100', '--seed', '1'], suite: 'soak',
  env: integration_env, depends: [feslad, sim_module], timeout: 1800, is_parallel: false)
benchmark('soak-bench', python, args: [files('soak.py'), '--trials', '10000', '--bench'],
  env: integration_env, depends: [feslad, sim_module], timeout: 0)

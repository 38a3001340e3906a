# Benchmarks: built with the tree, run by hand (never as timed tests).
bench_plan = executable('plan', 'plan.c', dependencies: patterns_dep)

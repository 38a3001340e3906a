#!/usr/bin/env python3
"""tests/bench/generated — the generated-pattern benchmark (issue #11): pass and refusal rates
per class over many random valid patterns, every accepted plan judged at all 16 corners of
the box and its centre. Never a timed test.

    FESLA_PLAN=build/patterns/fesla-plan tests/bench/generated.py [--count 10000] [--seed S]
                                                                  [--corners all|ci] [--shrink]
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "patterns"))
import generate  # noqa: E402

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--count" not in args:
        args += ["--count", "10000"]
    if "--corners" not in args:
        args += ["--corners", "all"]
    sys.exit(generate.main(args))

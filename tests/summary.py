#!/usr/bin/env python3
"""Print "N passed, N failed" from meson's testlog.json files (what CI reads last)."""
import json
import sys

counts = {}
for path in sys.argv[1:]:
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line:
                r = json.loads(line)["result"]
                counts[r] = counts.get(r, 0) + 1
passed = counts.get("OK", 0) + counts.get("EXPECTEDFAIL", 0)
skipped = counts.get("SKIP", 0)
failed = sum(v for k, v in counts.items() if k not in ("OK", "EXPECTEDFAIL", "SKIP"))
if skipped:
    print("%d skipped" % skipped)
print("%d passed, %d failed" % (passed, failed))

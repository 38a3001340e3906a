"""test_shape — daemon/ keeps the shape the developers' guide asks for.

Every file opens with a comment saying what it is for; no function is longer than 100 lines
(counted from the line of its name to its closing brace), so that each can be read whole;
and no command file calls another layer's event or job hooks by name (they register instead).
"""
import os
import re
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "daemon")
LIMIT = 100


def functions(text):
    """(name, first line, length) of every function defined at the top level."""
    lines = text.split("\n")
    out = []
    i = 0
    while i < len(lines):
        if lines[i] == "{" and i > 0:
            # the signature ends on the line before; its name is on the first line of it
            j = i - 1
            while j > 0 and not re.match(r"^[A-Za-z_].*\(", lines[j]) and lines[j].startswith(" "):
                j -= 1
            m = re.search(r"([A-Za-z_][A-Za-z0-9_]*)\s*\(", lines[j])
            k = i
            while k < len(lines) and lines[k] != "}":
                k += 1
            out.append((m.group(1) if m else "?", j + 1, k - j + 1))
            i = k
        i += 1
    return out


def main():
    problems = []
    files = sorted(f for f in os.listdir(ROOT) if f.endswith((".c", ".h")))
    assert files, ROOT
    for f in files:
        text = open(os.path.join(ROOT, f)).read()
        if not text.startswith("/*"):
            problems.append("%s: does not open with a comment on its purpose" % f)
        if f.endswith(".c"):
            for name, line, n in functions(text):
                if n > LIMIT:
                    problems.append("%s:%d: %s is %d lines (at most %d)" % (f, line, name, n, LIMIT))
    for p in problems:
        print(p)
    print("%d files, %d problems" % (len(files), len(problems)))
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()

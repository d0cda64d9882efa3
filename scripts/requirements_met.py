"""Whether this Python already has every pin of the given requirements files (exit 0) or
not (exit 1, naming what is missing): the Makefile installs only then, so ``make`` in a
git worktree whose ``.venv`` links to a shared one (its stamps older than the worktree's
files) leaves that environment alone.

    .venv/bin/python scripts/requirements_met.py requirements.txt [more.txt ...]

Only ``name==version`` lines are read (comments and blank lines skipped); anything else
(a range, an option, a URL) counts as not met, so pip is asked.
"""

import re
import sys
from importlib import metadata

PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.+!-]+)$")


def unmet(paths):
    """The lines of ``paths`` this Python does not satisfy, as ``'file: line (why)'``."""
    bad = []
    for path in paths:
        with open(path, encoding="utf-8") as f:
            for line in f:
                line = line.split("#", 1)[0].strip()
                if not line:
                    continue
                m = PIN.match(line)
                if m is None:
                    bad.append(f"{path}: {line} (not a name==version pin)")
                    continue
                try:
                    have = metadata.version(m.group(1))
                except metadata.PackageNotFoundError:
                    bad.append(f"{path}: {line} (not installed)")
                    continue
                if have != m.group(2):
                    bad.append(f"{path}: {line} ({have} installed)")
    return bad


def main(argv):
    bad = unmet(argv)
    for line in bad:
        print(f"needed: {line}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The Makefile's environment steps: pip runs only when a pin is missing
(scripts/requirements_met.py), so a git worktree whose .venv links to a shared environment,
with stamps older than the worktree's files, leaves that environment alone."""

import os
import shutil
import subprocess
import sys

import pytest

from helpers import REPO

sys.path.insert(0, str(REPO / "scripts"))
import requirements_met  # noqa: E402


def test_pins_are_met_by_this_python_and_a_missing_or_other_version_is_named(tmp_path):
    import numpy

    req = tmp_path / "r.txt"
    req.write_text(f"# a comment\n\nnumpy=={numpy.__version__}  # pinned\n")
    assert requirements_met.unmet([req]) == []
    req.write_text("numpy==0.0.1\nno-such-package-lcd==1.0\nscipy>=1\n")
    bad = requirements_met.unmet([req])
    assert len(bad) == 3 and f"({numpy.__version__} installed)" in bad[0]
    assert "not installed" in bad[1] and "not a name==version pin" in bad[2]


@pytest.mark.skipif(shutil.which("make") is None or os.name != "posix", reason="make, a POSIX shell")
def test_make_installs_nothing_into_an_environment_that_has_every_pin(tmp_path):
    for name in ("Makefile", "requirements.txt", "requirements-blender.txt", "requirements-test.txt"):
        shutil.copy(REPO / name, tmp_path / name)
    (tmp_path / "scripts").mkdir()
    shutil.copy(REPO / "scripts" / "requirements_met.py", tmp_path / "scripts")
    log = tmp_path / "pip.log"
    # a stand-in .venv (as a linked shared one): its python runs this one, pip only logs
    (tmp_path / ".venv" / "bin").mkdir(parents=True)
    py = tmp_path / ".venv" / "bin" / "python"
    py.write_text(f'#!/bin/sh\nif [ "$1" = "-m" ] && [ "$2" = "pip" ]; then echo "$*" >> {log}; exit 0; fi\n'
                  f'exec {sys.executable} "$@"\n')
    py.chmod(0o755)
    stamps = [tmp_path / ".venv" / s for s in (".runtime", ".blender", ".test")]
    for s in stamps:
        s.touch()
        os.utime(s, (1e9, 1e9))  # older than the requirements files, as in a new worktree
    p = subprocess.run(["make", ".venv/.test"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert not log.exists(), log.read_text()
    assert [s.stat().st_mtime for s in stamps] == [1e9] * 3  # not even the stamps touched
    # a pin this Python lacks: pip is asked for that file only
    with open(tmp_path / "requirements-test.txt", "a") as f:
        f.write("no-such-package-lcd==1.0\n")
    p = subprocess.run(["make", ".venv/.test"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert log.read_text().split("\n")[:-1] == ["-m pip install --quiet -r requirements-test.txt"]
    assert "no-such-package-lcd==1.0 (not installed)" in p.stderr

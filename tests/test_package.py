"""The solver package: never loads bpy, and imports itself only relatively (so the same
code runs as top-level ``solver`` and as a sub-package of the installed extension)."""

import re
import subprocess
import sys

from conftest import REPO


def test_import_solver_does_not_load_bpy():
    code = "import sys, solver; print('bpy' in sys.modules, sorted(solver.__all__)[:1])"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.split()[0] == "False"


def test_solver_modules_use_relative_imports_only():
    bad = []
    paths = sorted((REPO / "solver").rglob("*.py"))
    assert any(p.parent.name == "io" for p in paths)  # the sub-package is checked too
    for path in paths:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if re.match(r"\s*(from solver\b|import solver\b|import bpy|from bpy\b)", line):
                bad.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert not bad, "absolute or bpy imports in solver/: " + "; ".join(bad)

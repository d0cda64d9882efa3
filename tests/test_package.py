"""The solver package: never loads bpy, and imports itself only relatively (so the same
code runs as top-level ``solver`` and as a sub-package of the installed extension)."""

import re
import subprocess
import sys
import types

from helpers import REPO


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


def _all_groups():
    """``solver.__all__`` as written: its groups (split at the comment lines), in order."""
    text = (REPO / "solver" / "__init__.py").read_text()
    body = text[text.index("__all__ = ["):]
    body = body[:body.index("]")]
    groups = []
    for line in body.splitlines()[1:]:
        if line.strip().startswith("#"):
            groups.append([])
        else:
            groups[-1] += re.findall(r'"(\w+)"', line)
    return groups


def test_public_names_exist_once_sorted_within_each_stage():
    import solver

    groups = _all_groups()
    names = [n for g in groups for n in g]
    assert names == list(solver.__all__) and len(groups) >= 7
    assert len(set(names)) == len(names), "a name is exported twice"
    assert all(g == sorted(g) for g in groups), "each stage's names in sorted order"
    assert not [n for n in names if n.startswith("_") or not hasattr(solver, n)]
    public = {n for n in vars(solver) if not n.startswith("_")}
    modules = {n for n in public if isinstance(getattr(solver, n), types.ModuleType)}
    assert public - modules - set(names) == set(), "imported into solver but not exported"


def test_the_addon_imports_the_solver_through_its_public_names():
    import solver

    bad = []
    for path in sorted((REPO / "lcd_addon").glob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            m = re.match(r"\s*from \.\.solver(\S*) import (.*)", line)
            if m and (m.group(1) or not set(re.findall(r"\w+", m.group(2))) <= set(solver.__all__)):
                bad.append(f"{path.name}:{n}: {line.strip()}")
    assert not bad, "add-on imports past solver's public names: " + "; ".join(bad)


def test_names_are_imported_on_first_use_and_keep_their_meaning():
    """``import solver`` loads no stage (nor numpy); each public name is imported when used;
    a function named like its module (``solver.register``, ``solver.io.read_mesh``) stays
    the function after its module is imported, as when the package imported it eagerly."""
    code = """if True:
        import importlib, sys, types
        import solver
        print(sorted(m for m in sys.modules if m.startswith("solver")), "numpy" in sys.modules)
        from solver import register, read_mesh, LCDError
        import solver.fit, solver.landmark_map, solver.io.write_obj
        from solver.io import read_mesh as io_read_mesh
        fns = [solver.register, solver.fit, solver.landmark_map, solver.disk_conformal_map, solver.io.write_obj]
        print(all(isinstance(f, types.FunctionType) for f in fns), register is solver.register,
              read_mesh is io_read_mesh is importlib.import_module("solver.io.read_mesh").read_mesh,
              solver.register.__module__, "solver.bake" in sys.modules)
        print(set(solver.__all__) <= set(dir(solver)), hasattr(solver, "no_such_name"))
    """
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    lines = out.stdout.splitlines()
    assert lines[0] == "['solver', 'solver._lazy', 'solver.errors'] False", lines[0]
    assert lines[1] == "True True True solver.register False", lines[1]
    assert lines[2] == "True False", lines[2]

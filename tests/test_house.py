"""House rules the code must keep, read from its source with ``ast``.

- No function longer than MAX_LINES lines (a checklist such as ``validate_mesh`` excepted).
- No module of ``solver/`` or ``lcd_addon/`` takes a private name (``_x``) from another:
  what two modules share is public, documented, and found where it is defined.
- Settings defined once: the methods (``solver.options.METHODS``), the thresholds
  (``solver/tolerances.py``, which ``tests/tolerances.py`` imports), one landmark type
  (``FacePoint``) and one sparse factorisation (``solver/spd_factor.py``).
- Code says what it means, not which issue asked for it (no issue numbers in comments).

Each rule has a test that shows it sees a breach.
"""

import ast
import inspect
import re

import pytest

from helpers import REPO

#: The longest a function may be, from its ``def`` line to its last line, docstring included.
MAX_LINES = 80
#: Functions allowed to be longer: checklists that read best in one piece.
EXEMPT = {"validate_mesh"}
#: The folders held to the rules.
FOLDERS = ("solver", "lcd_addon")
#: Every folder of Python code in the repository.
CODE = FOLDERS + ("tests", "scripts", "benchmarks")


def _modules(folder, root=REPO):
    """``[(relative path, ast tree)]`` of the .py files under ``root / folder``."""
    out = []
    for path in sorted((root / folder).rglob("*.py")):
        out.append((path.relative_to(root).as_posix(), ast.parse(path.read_text(), filename=str(path))))
    return out


def _private(name):
    return name.startswith("_") and not name.startswith("__")


def _assigned_names(tree):
    """The names a module assigns at its top level."""
    names = set()
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else []
        for t in targets:
            names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
    return names


def long_functions(folder, root=REPO):
    """``[(path:line name, lines)]`` of the functions under ``root / folder`` over MAX_LINES
    lines."""
    found = []
    for rel, tree in _modules(folder, root):
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name not in EXEMPT:
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_LINES:
                    found.append((f"{rel}:{node.lineno} {node.name}", lines))
    return found


def private_borrowings(folder, root=REPO):
    """``path:line name`` of every private name a module under ``root / folder`` takes from
    another module of the project: ``from .m import _x``, or ``m._x`` of a module ``m`` it
    imported relatively (``from . import m``)."""
    found = []
    for rel, tree in _modules(folder, root):
        siblings = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                for alias in node.names:
                    if _private(alias.name):
                        found.append(f"{rel}:{node.lineno} {alias.name}")
                    if node.module is None:  # from . import m: m is a module
                        siblings.add(alias.asname or alias.name)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name)
                    and node.value.id in siblings):
                found.append(f"{rel}:{node.lineno} {node.value.id}.{node.attr}")
    return found


def method_name_lists(folder, root=REPO):
    """``path:line`` of every tuple or list of string literals naming the methods
    ('teichmuller' and 'harmonic', in any case) under ``root / folder``."""
    found = []
    for rel, tree in _modules(folder, root):
        for node in ast.walk(tree):
            if isinstance(node, (ast.Tuple, ast.List)):
                words = {e.value.lower() for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
                if {"teichmuller", "harmonic"} <= words:
                    found.append(f"{rel}:{node.lineno}")
    return found


def tolerance_copies(root=REPO):
    """``path: names`` of the modules that assign a name of ``solver/tolerances.py`` or
    ``tests/tolerances.py`` themselves (a copy, or another value under the same name)."""
    homes = {"solver/tolerances.py", "tests/tolerances.py"}
    names = set()
    for home in homes:
        names |= _assigned_names(ast.parse((root / home).read_text()))
    found = []
    for folder in CODE:
        if not (root / folder).is_dir():
            continue
        for rel, tree in _modules(folder, root):
            if rel not in homes and _assigned_names(tree) & names:
                found.append(f"{rel}: {', '.join(sorted(_assigned_names(tree) & names))}")
    return found


#: What factors or solves a sparse system (SciPy's SuperLU and its wrappers).
FACTORISATIONS = {"splu", "spsolve", "factorized", "cholesky", "spilu"}
#: Solves that still call SuperLU directly instead of :class:`solver.spd_factor.SPDFactor`:
#: the disk map's fold-repair patch, the fit's patch solve, the carried pieces' harmonic
#: offsets and the filled openings' harmonic positions. Routing the first through it
#: changes the ICT pair's source disk by 1e-8 (the iterations after it amplify the other
#: rounding), so moving them is a change of results for their modules' owners to make and
#: measure, not a refactor; the list only shrinks.
DIRECT_SOLVES = {"solver/carry.py", "solver/fit.py", "solver/pieces.py"}


def factorisations(folder, root=REPO):
    """The modules under ``root / folder`` that name a sparse factorisation, but
    ``solver/spd_factor.py``."""
    found = set()
    for rel, tree in _modules(folder, root):
        names = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        names |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
        if names & FACTORISATIONS and rel != "solver/spd_factor.py":
            found.add(rel)
    return found


def face_point_types(folder, root=REPO):
    """``path:line class`` of every class under ``root / folder`` whose fields are ``face``
    and ``bary``: a point inside a face, as a landmark is."""
    found = []
    for rel, tree in _modules(folder, root):
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                fields = {s.target.id for s in node.body if isinstance(s, ast.AnnAssign)
                          and isinstance(s.target, ast.Name)}
                if fields == {"face", "bary"}:
                    found.append(f"{rel}:{node.lineno} {node.name}")
    return found


#: An issue number in code: the word issue (or issues) then a number, with or without #.
ISSUE_NUMBER = re.compile(r"\bissues?\s*#?\d+", re.IGNORECASE)


def issue_numbers(folder, root=REPO):
    """``path:line`` of every line under ``root / folder`` that cites an issue by number."""
    found = []
    for path in sorted((root / folder).rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if ISSUE_NUMBER.search(line):
                found.append(f"{path.relative_to(root).as_posix()}:{n}")
    return found


# ---------------------------------------------------------------- the rules


@pytest.mark.parametrize("folder", FOLDERS)
def test_no_function_is_over_the_line_limit(folder):
    assert (REPO / folder).is_dir()
    assert long_functions(folder) == []


@pytest.mark.parametrize("folder", FOLDERS)
def test_no_module_borrows_a_private_name_of_another(folder):
    assert private_borrowings(folder) == []


def test_the_methods_are_named_once():
    from solver.cli import build_parser
    from solver.landmark_map import METHODS as LANDMARK_METHODS
    from solver.register import METHODS, register

    assert METHODS == ("fit",) + LANDMARK_METHODS
    found = [f for folder in FOLDERS for f in method_name_lists(folder)]
    assert len(found) == 1 and found[0].startswith("solver/options.py:"), found
    # the add-on's menu (Blender enum items, read without bpy) offers the same, in order
    tree = ast.parse((REPO / "lcd_addon" / "properties.py").read_text())
    items = next(n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "METHODS")
    assert tuple(ast.literal_eval(items)[i][0].lower() for i in range(len(items.elts))) == METHODS
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["register"]
    method = next(a for a in sub._actions if a.dest == "method")
    assert tuple(method.choices) == METHODS
    assert method.default == inspect.signature(register).parameters["method"].default


def test_tolerances_are_defined_once():
    tests_tol = ast.parse((REPO / "tests" / "tolerances.py").read_text())
    assert any(isinstance(n, ast.ImportFrom) and n.module == "solver.tolerances" for n in tests_tol.body)
    solver_names = _assigned_names(ast.parse((REPO / "solver" / "tolerances.py").read_text()))
    assert not solver_names & _assigned_names(tests_tol), "a solver tolerance copied into the tests'"
    assert tolerance_copies() == []


def test_sparse_systems_are_factored_by_spd_factor_only():
    found = set()
    for folder in FOLDERS:
        found |= factorisations(folder)
    assert found == DIRECT_SOLVES, "SuperLU called outside solver/spd_factor.py (or a listed solve moved)"


def test_one_landmark_type():
    found = [f for folder in FOLDERS for f in face_point_types(folder)]
    assert len(found) == 1 and found[0].startswith("solver/landmarks.py:") and found[0].endswith(" FacePoint")


@pytest.mark.parametrize("folder", CODE)
def test_code_names_no_issue_numbers(folder):
    assert issue_numbers(folder) == []


# ---------------------------------------------------------------- the rules see breaches


def test_the_rules_see_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(f"def long():\n{body}\n\n\ndef validate_mesh():\n{body}\n")
    assert long_functions("pkg", root=tmp_path) == [("pkg/m.py:1 long", MAX_LINES + 1)]


def test_the_rules_see_borrowings_copies_and_second_types(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("from .b import _helper, public\nfrom . import c\nimport os\n"
                              "x = c._state + c.__name__ + os._exit.__name__\n")
    (pkg / "b.py").write_text("METHODS = ('fit', 'Teichmuller', 'harmonic')\nBARY_SUM = 1e-6\n"
                              "from scipy.sparse.linalg import splu\n"
                              "class Where:\n    face: int\n    bary: tuple\n")
    (tmp_path / "solver").mkdir()
    (tmp_path / "tests").mkdir()
    (tmp_path / "solver" / "tolerances.py").write_text("BARY_SUM = 1e-6\n")
    (tmp_path / "tests" / "tolerances.py").write_text("from solver.tolerances import BARY_SUM\nFLOAT = 1e-12\n")
    (tmp_path / "tests" / "test_x.py").write_text("FLOAT = 1e-9\n# as is" + "sue 12 asked\n")
    assert private_borrowings("pkg", root=tmp_path) == ["pkg/a.py:1 _helper", "pkg/a.py:4 c._state"]
    assert method_name_lists("pkg", root=tmp_path) == ["pkg/b.py:1"]
    assert tolerance_copies(root=tmp_path) == ["tests/test_x.py: FLOAT"]
    assert factorisations("pkg", root=tmp_path) == {"pkg/b.py"}
    assert face_point_types("pkg", root=tmp_path) == ["pkg/b.py:4 Where"]
    assert issue_numbers("tests", root=tmp_path) == ["tests/test_x.py:2"]

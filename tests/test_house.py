"""House rules the code must keep, read from its source with ``ast``: no function longer
than MAX_LINES lines (a checklist such as ``validate_mesh`` excepted)."""

import ast

import pytest

from helpers import REPO

#: The longest a function may be, from its ``def`` line to its last line, docstring included.
MAX_LINES = 80
#: Functions allowed to be longer: checklists that read best in one piece.
EXEMPT = {"validate_mesh"}
#: The folders held to the rule.
FOLDERS = ("solver", "lcd_addon")


def long_functions(folder, root=REPO):
    """``[(path:line name, lines)]`` of the functions under ``root / folder`` over MAX_LINES
    lines."""
    found = []
    for path in sorted((root / folder).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name not in EXEMPT:
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_LINES:
                    found.append((f"{path.relative_to(root).as_posix()}:{node.lineno} {node.name}", lines))
    return found


@pytest.mark.parametrize("folder", FOLDERS)
def test_no_function_is_over_the_line_limit(folder):
    assert (REPO / folder).is_dir()
    assert long_functions(folder) == []


def test_the_rule_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(f"def long():\n{body}\n\n\ndef validate_mesh():\n{body}\n")
    assert long_functions("pkg", root=tmp_path) == [("pkg/m.py:1 long", MAX_LINES + 1)]

"""The project's mathematics lives in docs/math.md, and every reference to it resolves.

Docstrings and comments cite "docs/math.md section N" (or "sections N and M"); each such N
must be a section of docs/math.md. Nothing may point to a mathematics note by another name,
or to a path outside the repository (only the tests' and benchmarks' data folder
``../shared/data`` is outside by design).
"""

import re
from pathlib import Path

from helpers import REPO

DOC = REPO / "docs" / "math.md"

#: The sections, fixed for the whole project (docstrings cite them by number).
SECTIONS = {
    1: "Pipeline",
    2: "Discrete maps and the PL Beltrami coefficient",
    3: "The linear Beltrami system",
    4: "The free boundary",
    5: "Admissible quadratic differentials and their exact integrals",
    6: "The extremal step and its dual",
    7: "The harmonic step",
    8: "Staging the landmarks",
    9: "Unmatched parts and weights",
    10: "Properties used as tests",
    11: "Fitting the surfaces (the fit method)",
    12: "Openings, pieces and closed meshes",
    13: "Transfer (bake, shape keys)",
}

# Between words of a reference: spaces, a line break, and a comment's "#" on the next line.
_GAP = r"[\s#]+"
_REFERENCE = re.compile(
    r"docs/math\.md,?" + _GAP + r"sections?" + _GAP
    + r"(\d+(?:[\s#]*(?:,|and|or|to|-)[\s#]*\d+)*)", re.IGNORECASE)
_NUMBER = re.compile(r"\d+")
_NOTE_NAME = re.compile(r"math\.md", re.IGNORECASE)
# A path out of the repository: "shared/..." or "../..." other than the data folder, an
# absolute /work/ path, or the same built with pathlib's "/" ("shared" / "paper").
_OUTSIDE = re.compile(r"shared/(?!data\b)|\.\./(?!shared/data\b)|/work/|\"shared\"\s*/\s*\"(?!data\")")


def _scanned_files():
    """Every .py file of the repository's code, tests, scripts and benchmarks, README.md and
    the docs (this file excepted: it spells the forbidden patterns out)."""
    files = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), *sorted(REPO.glob("*.py"))]
    for folder in ("solver", "lcd_addon", "scripts", "benchmarks", "tests"):
        files += sorted((REPO / folder).rglob("*.py"))
    return [f for f in files if f.resolve() != Path(__file__).resolve()]


def _line(text, pos):
    return text.count("\n", 0, pos) + 1


def _hits(pattern, accept=lambda text, m: False):
    """``path:line: match`` for every match of ``pattern`` that ``accept`` does not allow."""
    out = []
    for path in _scanned_files():
        text = path.read_text(encoding="utf-8")
        for m in pattern.finditer(text):
            if not accept(text, m):
                out.append(f"{path.relative_to(REPO)}:{_line(text, m.start())}: {m.group(0)!r}")
    return out


def doc_sections():
    """``{number: title}`` of the ``## N. Title`` headings of docs/math.md, in order."""
    heads = re.findall(r"^## (\d+)\. (.+?)\s*$", DOC.read_text(encoding="utf-8"), re.MULTILINE)
    return {int(n): title for n, title in heads}


def test_math_doc_has_the_fixed_sections_in_order():
    heads = re.findall(r"^## (\d+)\. ", DOC.read_text(encoding="utf-8"), re.MULTILINE)
    assert [int(n) for n in heads] == sorted(SECTIONS)
    assert doc_sections() == SECTIONS


def test_every_cited_section_exists():
    sections = doc_sections()
    missing = []
    for path in _scanned_files():
        text = path.read_text(encoding="utf-8")
        for m in _REFERENCE.finditer(text):
            for n in _NUMBER.findall(m.group(1)):
                if int(n) not in sections:
                    missing.append(f"{path.relative_to(REPO)}:{_line(text, m.start())}: section {n}")
    assert not missing, "references to sections docs/math.md lacks:\n" + "\n".join(missing)


def test_the_reference_pattern_reads_every_form():
    # the forms the code uses, on one line or wrapped in a comment
    text = ("docs/math.md section 5; docs/math.md sections 6 and 7; (docs/math.md, section 2)\n"
            "# see docs/math.md\n# section 14, docs/math.md sections 3-4, 8 or 9")
    found = [_NUMBER.findall(m.group(1)) for m in _REFERENCE.finditer(text)]
    assert found == [["5"], ["6", "7"], ["2"], ["14"], ["3", "4", "8", "9"]]


def test_the_mathematics_is_cited_by_its_path_in_the_repository():
    wrong = _hits(_NOTE_NAME, lambda text, m: text[max(m.start() - 5, 0):m.end()] == "docs/math.md")
    assert not wrong, "cite the mathematics as docs/math.md:\n" + "\n".join(wrong)


def test_no_path_outside_the_repository_but_the_data_folder():
    outside = _hits(_OUTSIDE)
    assert not outside, "paths outside the repository:\n" + "\n".join(outside)
    # the patterns catch what they are for, and let the data folder through
    for bad in ("../shared/MATH.md", "shared/paper/x.md", "/work/shared", '"shared" / "paper"'):
        assert _OUTSIDE.search(bad), bad
    for good in ("../shared/data", 'REPO.parent / "shared" / "data"', "shared/data/ict"):
        assert not _OUTSIDE.search(good), good

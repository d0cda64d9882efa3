"""The build backend of pyproject.toml (PEP 517, PEP 660): the ``solver`` package as a wheel.

In the tree, with no requirements, so that ``pip install .`` and ``pip install -e .`` need
neither a network nor setuptools: the wheel is a zip of ``solver/`` (Python files only) and
its metadata, read from pyproject.toml's ``[project]`` table; the editable wheel holds a
path hook that imports ``solver`` from this checkout and nothing else (not the checkout's
other folders). Not part of the Blender extension (its manifest leaves this folder out).
"""

import base64
import hashlib
import io
import tarfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "solver"


def _project():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _dist(p):
    return p["name"].replace("-", "_"), p["version"]


def _metadata(p):
    lines = ["Metadata-Version: 2.1", f"Name: {p['name']}", f"Version: {p['version']}",
             f"Summary: {p.get('description', '')}", f"Requires-Python: {p.get('requires-python', '')}"]
    lic = p.get("license", {})
    if isinstance(lic, dict) and "text" in lic:
        lines.append(f"License: {lic['text']}")
    lines += [f"Requires-Dist: {d}" for d in p.get("dependencies", [])]
    lines.append("Description-Content-Type: text/markdown")
    readme = ROOT / p["readme"] if "readme" in p else None
    text = readme.read_text() if readme is not None and readme.is_file() else ""
    return "\n".join(lines) + "\n\n" + text


def _dist_info(p, name, version):
    """{path in the wheel: bytes} of the .dist-info folder (without RECORD)."""
    info = f"{name}-{version}.dist-info"
    scripts = "".join(f"{k} = {v}\n" for k, v in p.get("scripts", {}).items())
    return {f"{info}/METADATA": _metadata(p).encode(),
            f"{info}/WHEEL": b"Wheel-Version: 1.0\nGenerator: lcd_build\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
            f"{info}/entry_points.txt": f"[console_scripts]\n{scripts}".encode(),
            f"{info}/top_level.txt": f"{PACKAGE}\n".encode()}


def _write_wheel(directory, files):
    p = _project()
    name, version = _dist(p)
    files = {**files, **_dist_info(p, name, version)}
    record_name = f"{name}-{version}.dist-info/RECORD"
    rows = []
    for path, data in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        rows.append(f"{path},sha256={digest},{len(data)}")
    rows.append(f"{record_name},,")
    files[record_name] = ("\n".join(rows) + "\n").encode()
    wheel = f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(Path(directory) / wheel, "w", zipfile.ZIP_DEFLATED) as z:
        for path, data in files.items():
            z.writestr(zipfile.ZipInfo(path, date_time=(2020, 1, 1, 0, 0, 0)), data, zipfile.ZIP_DEFLATED)
    return wheel


def _sources():
    """{path: bytes} of the package's Python files."""
    return {f.relative_to(ROOT).as_posix(): f.read_bytes()
            for f in sorted((ROOT / PACKAGE).rglob("*.py")) if "__pycache__" not in f.parts}


# --------------------------------------------------------------------------- PEP 517 hooks


def get_requires_for_build_wheel(config_settings=None):
    return []


def get_requires_for_build_editable(config_settings=None):
    return []


def get_requires_for_build_sdist(config_settings=None):
    return []


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    return _write_wheel(wheel_directory, _sources())


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    """A wheel whose .pth installs a finder for ``solver`` in this checkout (PEP 660)."""
    hook = f'''"""Imports the LCD solver from its checkout (an editable install)."""
import importlib.util
import sys

_ROOT = {str(ROOT / PACKAGE)!r}


class _Finder:
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name != {PACKAGE!r}:
            return None
        return importlib.util.spec_from_file_location(
            name, _ROOT + "/__init__.py", submodule_search_locations=[_ROOT])


if _Finder not in sys.meta_path:
    sys.meta_path.append(_Finder)
'''
    module = "__editable___lcd_solver_finder"
    return _write_wheel(wheel_directory, {f"{module}.py": hook.encode(),
                                          f"__editable__.lcd_solver.pth": f"import {module}\n".encode()})


def build_sdist(sdist_directory, config_settings=None):
    p = _project()
    name, version = _dist(p)
    base = f"{name}-{version}"
    files = {**_sources(), "pyproject.toml": (ROOT / "pyproject.toml").read_bytes(),
             "README.md": (ROOT / "README.md").read_bytes(),
             "_build_backend/lcd_build.py": Path(__file__).read_bytes()}
    out = f"{base}.tar.gz"
    with tarfile.open(Path(sdist_directory) / out, "w:gz") as tar:
        for path, data in files.items():
            info = tarfile.TarInfo(f"{base}/{path}")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return out

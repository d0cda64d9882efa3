"""Checks on the files a command is about to write, before any work is done.

An output may not be one of the command's inputs (the same file by any name: a relative
path, a symbolic or hard link), another output, a folder, a device, a FIFO or a socket
(``/dev/null`` included: every output is written through a temporary file renamed into
place, which a device cannot take); its folder must exist and be writable; its name must
end in what is written there (``.npz``, ``.json``, ``.obj``, ``.png``).
"""

import os
import stat
from pathlib import Path

from ..errors import LCDError


def check_outputs(outputs, inputs=()):
    """Refuse outputs that would lose data or be misnamed, naming the file and the option.

    Parameters
    ----------
    outputs : sequence of (path, option, suffixes)
        Each output file, the option that names it (``'--out'``) and the name endings it
        may have (``('.npz',)``; empty: any).
    inputs : sequence of path
        The command's input files (missing ones are ignored here: their readers say so).

    Raises
    ------
    LCDError
        The first problem found.
    """
    seen = {}
    ins = [(p, _identity(p)) for p in inputs if p is not None]
    for path, option, suffixes in outputs:
        path = Path(path)
        _check_kind(path, option)
        _check_name(path, option, suffixes)
        ident = _identity(path)
        for p, other in ins:
            if ident is not None and ident == other:
                raise LCDError(f"{path}: {option} would overwrite the input {p}; give another file name")
        key = ident or os.path.abspath(path)
        if key in seen:
            raise LCDError(f"{path}: {option} and {seen[key]} name the same file")
        seen[key] = option
        for p, _ in ins:
            if os.path.abspath(path) == os.path.abspath(p):
                raise LCDError(f"{path}: {option} would overwrite the input {p}; give another file name")


def _identity(path):
    """(device, inode) of an existing file, None for a path that does not exist."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def _check_name(path, option, suffixes):
    if suffixes and path.suffix.lower() not in suffixes:
        what = " or ".join(suffixes)
        raise LCDError(f"{path}: {option} writes a {_KIND.get(suffixes[0], suffixes[0])} file, so its "
                       f"name must end in {what}{_HINT.get((option, path.suffix.lower()), '')}")


_KIND = {".npz": "NumPy .npz", ".json": "JSON", ".obj": "OBJ", ".png": "PNG"}
_HINT = {("--out", ".obj"): " (for the morphed source as an OBJ mesh, add --out-mesh MORPHED.obj)",
         ("--out", ".ply"): " (for the morphed source as an OBJ mesh, add --out-mesh MORPHED.obj)"}


def _check_kind(path, option):
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise LCDError(f"{path}: cannot check it for {option} ({e.strerror or e})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise LCDError(f"{path}: is a folder (for {option}); give a file name")
        if not stat.S_ISREG(st.st_mode):
            raise LCDError(f"{path}: is a device, FIFO or socket, not a file (for {option}); "
                           "outputs are written to a temporary file and renamed into place")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise LCDError(f"{path}: folder {folder} does not exist (for {option})")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise LCDError(f"{path}: folder {folder} is not writable (for {option})")

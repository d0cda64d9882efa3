"""The OBJ reader: a file's vertices, polygons and texture coordinates, vectorised over its
bytes, every broken line refused with its line number.

Read as the format is written (Wavefront OBJ, appendix B1 of the Advanced Visualizer
manual): keywords and fields are separated by any white space (spaces or tabs), ``#``
starts a comment, a line ending in ``\\`` continues on the next; ``v x y z [w | r g b]``,
``vt u [v [w]]``, ``f v1[/vt1][/vn1] ...`` with at least three corners, indices from 1,
negative ones counting back from the last ``v`` (``vt``) line *before* the face. Other
statements (normals, groups, materials, lines, smoothing) do not change the mesh and are
skipped.
"""

import re
import warnings

import numpy as np

from ..errors import MeshError

_SPACE, _NL, _SLASH = 32, 10, 47
# white space other than the newline becomes a plain space
_WHITE = bytes.maketrans(b"\t\f\v", b"   ")


def read_obj(data):
    """Polygon corners of an OBJ file.

    Parameters
    ----------
    data : bytes
        The file.

    Returns
    -------
    V : (n,3) float64
        One row per ``v`` line, in file order.
    corners : (k,) int64
        The polygons' vertex ids (0-based), polygon after polygon.
    counts : (p,) int64
        Corners per polygon (``f`` line), in file order.
    corner_uv : (k,2) float64 or None
        Per corner, its ``vt`` (u, v); None unless every corner names one.

    Raises
    ------
    MeshError
        ``line N: ...`` for a ``v`` line with fewer than three numbers or one that is not
        a number, a ``vt`` line without one, an ``f`` line with fewer than three corners or
        a corner that is not an index, index 0, or an index naming no ``v`` (``vt``) line.
    """
    text, line_no = _clean(data)
    arr = np.frombuffer(text, dtype=np.uint8)
    ends = np.flatnonzero(arr == _NL)
    starts = np.r_[0, ends[:-1] + 1]
    pad = np.r_[arr, np.full(3, _NL, np.uint8)]
    c0, c1, c2 = pad[starts], pad[starts + 1], pad[starts + 2]
    sep1 = (c1 == _SPACE) | (c1 == _NL)
    kinds = {"v": (c0 == ord("v")) & sep1, "f": (c0 == ord("f")) & sep1,
             "vt": (c0 == ord("v")) & (c1 == ord("t")) & ((c2 == _SPACE) | (c2 == _NL))}
    prev = np.r_[_NL, arr[:-1]]
    tok = np.flatnonzero((arr != _SPACE) & (arr != _NL) & ((prev == _SPACE) | (prev == _NL)))
    lines = {}
    for kind, rows in kinds.items():
        rows = np.flatnonzero(rows)
        a, b = starts[rows] + len(kind), ends[rows]  # content after the keyword, to the newline
        lines[kind] = (rows, a, b, np.searchsorted(tok, b) - np.searchsorted(tok, a))
    V = _vertices(text, arr, lines["v"], line_no)
    uv = _texcoords(text, arr, lines["vt"], line_no)
    corners, counts, corner_vt = _faces(text, arr, lines, tok, line_no, len(V), 0 if uv is None else len(uv))
    corner_uv = None if corner_vt is None or uv is None else np.take(uv, corner_vt, axis=0)
    return V, corners, counts, corner_uv


def _clean(data):
    """The text as one line per statement (continuations joined, white space as spaces,
    comments blanked, leading spaces dropped, a final newline) and the file's line number
    of each of its lines (None: line k is line k + 1)."""
    text = data
    if b"\r" in text:  # (each search a fraction of the pass it spares)
        text = text.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    if b"\t" in text or b"\f" in text or b"\v" in text:
        text = text.translate(_WHITE)
    if b"#" in text:
        text = re.sub(rb"#[^\n]*", b"", text)
    line_no = None
    if b"\\\n" in text:
        parts = text.split(b"\n")
        joined, line_no, k = [], [], 0
        while k < len(parts):
            line_no.append(k + 1)
            piece = parts[k]
            while piece.endswith(b"\\") and k + 1 < len(parts):
                k += 1
                piece = piece[:-1] + b" " + parts[k]
            joined.append(piece)
            k += 1
        text, line_no = b"\n".join(joined), np.asarray(line_no)
    if text.startswith(b" ") or b"\n " in text:  # (the search costs a fifth of the sub)
        text = re.sub(rb"(?m)^ +", b"", text)
    if not text.endswith(b"\n"):
        text += b"\n"
    return text, line_no


def _line(line_no, row):
    return int(row) + 1 if line_no is None else int(line_no[row])


def _numbers(text, arr, a, b, dtype, kw):
    """All white-space separated numbers in the byte ranges [a, b] (each with its newline),
    the contents of the lines of keyword ``kw``, in order; fewer than there are fields when
    one of them is not a number of ``dtype``."""
    if len(a) == 0:
        return np.zeros(0, dtype)
    if np.all(a[1:] == b[:-1] + 1 + len(kw)):  # consecutive lines: one slice, keywords blanked
        chunk = text[a[0]:b[-1] + 1].replace(b"\n" + kw.encode(), b"\n" + b" " * len(kw))
    else:
        mark = np.zeros(len(arr) + 1, dtype=np.int8)
        mark[a] += 1
        mark[b + 1] -= 1
        keep = np.cumsum(mark[:-1], dtype=np.int8).astype(bool)
        chunk = arr[keep].tobytes()
    if dtype is np.int64:
        chunk = chunk.replace(b"/", b" ")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return np.fromstring(chunk, dtype=dtype, sep=" ")


#: A face corner: v, v/vt, v//vn or v/vt/vn.
_CORNER = re.compile(rb"[-+]?\d+(?:/[-+]?\d+(?:/[-+]?\d+)?|//[-+]?\d+)?")


def _first_bad(text, lines, line_no, what):
    """MeshError for the first line of ``lines`` with a field that is not a number (a face
    corner) (the error path: line by line)."""
    rows, a, b, _ = lines
    for r, s, e in zip(rows.tolist(), a.tolist(), b.tolist()):
        for field in text[s:e].split():
            if what == "f":
                ok = _CORNER.fullmatch(field) is not None
            else:
                try:
                    float(field)
                    ok = True
                except ValueError:
                    ok = False
            if not ok:
                line = text[s - len(what):e].decode(errors="replace").strip()
                need = "a vertex index v, v/vt, v//vn or v/vt/vn" if what == "f" else "a number"
                raise MeshError(f"line {_line(line_no, r)}: '{field.decode(errors='replace')}' in "
                                f"'{line}' is not {need}")
    raise MeshError(f"cannot read the '{what}' lines")


def _vertices(text, arr, lines, line_no):
    rows, a, b, count = lines
    short = np.flatnonzero(count < 3)
    if len(short):
        k = short[0]
        raise MeshError(f"line {_line(line_no, rows[k])}: a 'v' line needs three coordinates x y z, "
                        f"this one has {int(count[k])}")
    flat = _numbers(text, arr, a, b, np.float64, "v")
    if flat.size != count.sum():
        _first_bad(text, lines, line_no, "v")
    first = np.cumsum(count) - count
    return np.take(flat, first[:, None] + np.arange(3)) if len(rows) else np.zeros((0, 3))


def _texcoords(text, arr, lines, line_no):
    rows, a, b, count = lines
    if not len(rows):
        return None
    empty = np.flatnonzero(count < 1)
    if len(empty):
        raise MeshError(f"line {_line(line_no, rows[empty[0]])}: a 'vt' line needs a texture "
                        "coordinate u [v]")
    flat = _numbers(text, arr, a, b, np.float64, "vt")
    if flat.size != count.sum():
        _first_bad(text, lines, line_no, "vt")
    first = np.cumsum(count) - count
    uv = np.zeros((len(rows), 2))
    uv[:, 0] = flat[first]
    two = count >= 2
    uv[two, 1] = flat[first[two] + 1]
    return uv


def _faces(text, arr, lines, tok, line_no, n_v, n_vt):
    """corners, counts and per-corner vt ids (or None) of the ``f`` lines."""
    rows, a, b, count = lines["f"]
    short = np.flatnonzero(count < 3)
    if len(short):
        k = short[0]
        raise MeshError(f"line {_line(line_no, rows[k])}: an 'f' line needs at least three vertices, "
                        f"this one has {int(count[k])}")
    if not len(rows):
        return np.zeros(0, np.int64), np.zeros(0, np.int64), None
    # Each corner (token) is v, v/vt, v//vn or v/vt/vn: its slashes say which.
    slash = np.flatnonzero(arr == _SLASH)
    n_corners = int(count.sum())
    if len(slash):
        t0 = np.searchsorted(tok, a)
        starts = tok[np.repeat(t0, count) + _ramp(count)]  # first byte of every corner, in order
        owner = np.searchsorted(starts, slash, side="right") - 1  # the corner of each slash
        inside = owner >= 0
        owner, slash = owner[inside], slash[inside]
        n_slash = np.bincount(owner, minlength=n_corners)
        double = np.zeros(n_corners, dtype=bool)
        double[owner[(arr[np.minimum(slash + 1, len(arr) - 1)] == _SLASH)]] = True
    else:  # v corners only (no v/vt, v//vn or v/vt/vn anywhere)
        n_slash, double = np.zeros(n_corners, np.int64), np.zeros(n_corners, dtype=bool)
    per = 1 + n_slash - double
    flat = _numbers(text, arr, a, b, np.int64, "f")
    if flat.size != per.sum() or np.any(n_slash > 2):
        _first_bad(text, lines["f"], line_no, "f")
    first = np.cumsum(per) - per
    v = _resolve(flat[first], rows, count, lines["v"][0], n_v, line_no, "vertex", "v")
    has_vt = (n_slash >= 1) & ~double
    corner_vt = None
    if has_vt.all() and n_vt:
        corner_vt = _resolve(flat[first + 1], rows, count, lines["vt"][0], n_vt, line_no,
                             "texture coordinate", "vt")
    return v, count.astype(np.int64), corner_vt


def _resolve(raw, rows, count, def_rows, n, line_no, what, kw):
    """1-based and negative OBJ indices to 0-based; negative ones count back from the last
    definition before the face's line (``rows`` (p,) the faces' lines, ``count`` their
    corners)."""
    face_row = before = None
    if np.any(raw < 0):
        face_row = np.repeat(rows, count)
        before = np.searchsorted(def_rows, face_row)
        idx = np.where(raw > 0, raw - 1, raw + before)
    else:
        idx = raw - 1
    bad = np.flatnonzero((raw == 0) | (idx < 0) | (idx >= n))
    if len(bad):
        if face_row is None:
            face_row = np.repeat(rows, count)
        k = bad[0]
        where = f"line {_line(line_no, face_row[k])}"
        if raw[k] == 0:
            raise MeshError(f"{where}: {what} index 0 in an 'f' line (OBJ indices start at 1)")
        span = f"{int(before[k])} '{kw}' lines before it" if raw[k] < 0 else f"{n} '{kw}' lines"
        raise MeshError(f"{where}: an 'f' line refers to {what} {int(raw[k])}, out of range: the file has "
                        f"{span}")
    return idx


def _ramp(counts):
    """0..c-1 for every count, concatenated."""
    ends = np.cumsum(counts)
    return np.arange(ends[-1] if len(ends) else 0) - np.repeat(ends - counts, counts)

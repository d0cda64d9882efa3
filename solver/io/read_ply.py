"""Binary PLY elements whose list properties vary in length (faces mixing triangles and
quads, as Blender writes them), which trimesh's reader refuses.

A PLY file is a header (``element NAME COUNT`` followed by its ``property TYPE NAME`` and
``property list COUNT_TYPE TYPE NAME`` lines) and the elements' records, one after the
other. Elements without list properties are read at once through a structured dtype; a
record with lists is as long as its lists, so those are walked record by record (a few
hundred thousand faces take a fraction of a second).
"""

import struct

import numpy as np

from ..errors import MeshError

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def binary_ply_elements(data):
    """The elements of a binary PLY file.

    Parameters
    ----------
    data : bytes

    Returns
    -------
    dict
        ``{element: {"length": count, "data": {property: values}}}``: a scalar property is
        an (count,) array, a list property an object array of (k,) arrays.

    Raises
    ------
    MeshError
        An ASCII or malformed header, an unknown type, or a file that ends early.
    """
    fmt, elements, offset = _header(data)
    if fmt == "ascii":
        raise MeshError("not a binary PLY")
    end = "<" if fmt == "binary_little_endian" else ">"
    out = {}
    for name, count, props in elements:
        if not any(p[1] for p in props):  # no lists: one structured read
            dt = np.dtype([(p[0], end + p[2]) for p in props])
            if offset + count * dt.itemsize > len(data):
                raise MeshError(f"file ends inside element '{name}'")
            rec = np.frombuffer(data, dtype=dt, count=count, offset=offset)
            offset += count * dt.itemsize
            out[name] = {"length": count, "data": {p[0]: rec[p[0]] for p in props}}
        else:
            values, offset = _walk(data, offset, count, props, end, name)
            out[name] = {"length": count, "data": values}
    return out


def _header(data):
    """(format, [(element, count, [(property, is_list, type, count_type)]), ...], data offset)."""
    stop = data.find(b"end_header")
    if not data.startswith(b"ply") or stop < 0:
        raise MeshError("not a PLY file (no 'ply' ... 'end_header')")
    nl = data.find(b"\n", stop)
    offset = len(data) if nl < 0 else nl + 1
    fmt, elements = None, []
    for raw in data[:stop].decode("ascii", errors="replace").splitlines()[1:]:
        w = raw.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        if w[0] == "format" and len(w) >= 2:
            fmt = w[1]
        elif w[0] == "element" and len(w) == 3:
            elements.append((w[1], int(w[2]), []))
        elif w[0] == "property" and elements:
            if w[1] == "list" and len(w) == 5 and w[2] in _TYPES and w[3] in _TYPES:
                elements[-1][2].append((w[4], True, _TYPES[w[3]], _TYPES[w[2]]))
            elif len(w) == 3 and w[1] in _TYPES:
                elements[-1][2].append((w[2], False, _TYPES[w[1]], None))
            else:
                raise MeshError(f"cannot read the PLY header line '{raw.strip()}'")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"unknown PLY format {fmt!r}")
    return fmt, elements, offset


def _walk(data, offset, count, props, end, name):
    """Records with list properties, one by one: ``({property: values}, offset after)``."""
    codes = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}
    scalars = {p[0]: np.empty(count, dtype=end + p[2]) for p in props if not p[1]}
    lists = {p[0]: np.empty(count, dtype=object) for p in props if p[1]}
    readers = []
    for pname, is_list, typ, ctype in props:
        size = np.dtype(typ).itemsize
        if is_list:
            readers.append((pname, True, struct.Struct(end + codes[ctype]), np.dtype(end + typ), size))
        else:
            readers.append((pname, False, struct.Struct(end + codes[typ]), None, size))
    try:
        for i in range(count):
            for pname, is_list, st, dt, size in readers:
                (v,) = st.unpack_from(data, offset)
                offset += st.size
                if is_list:
                    lists[pname][i] = np.frombuffer(data, dtype=dt, count=int(v), offset=offset)
                    offset += int(v) * size
                else:
                    scalars[pname][i] = v
    except (struct.error, ValueError):
        raise MeshError(f"file ends inside element '{name}' (record {i} of {count})") from None
    return {**scalars, **lists}, offset

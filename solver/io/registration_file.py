"""The registration file, ``RESULT.npz``: what ``register`` writes and ``bake`` reads.

One NumPy ``.npz`` archive of the arrays of a :class:`solver.register.Registration`; the
names, shapes and types are defined here once, for the command line, the demo and the
transfers that read a registration back (docs/math.md section 13).
"""

import io

import numpy as np

from ..errors import LCDError

#: The arrays of a registration file, in order: ``name: (shape, dtype)``, the shape in
#: ``n_s``, ``m_s`` (the source's vertices and faces) and ``n_t`` (the target's vertices);
#: the README says what each holds. ``uv`` (m_s,3,2) follows when the target has UVs.
REGISTRATION_ARRAYS = {
    "positions": (("n_s", 3), np.float64),
    "target_face": (("n_s",), np.int64),
    "target_bary": (("n_s", 3), np.float64),
    "mu": (("m_s",), np.complex128),
    "folded": (("m_s",), bool),
    "registered": (("m_s",), bool),
    "registered_vertices": (("n_s",), bool),
    "carried_by": (("n_s",), np.int8),
    "source_disk": (("n_s", 2), np.float64),
    "target_disk": (("n_t", 2), np.float64),
    "disk_map": (("n_s", 2), np.float64),
}
#: The arrays the transfers (bake, shape keys) read.
TRANSFER_ARRAYS = ("disk_map", "target_disk", "target_face", "target_bary")
#: ... and read when present (how each vertex was placed: carried pieces follow a key as
#: they followed the registration; a file without it transfers every vertex alike).
OPTIONAL_TRANSFER_ARRAYS = ("carried_by",)


def shape_text(shape):
    """A shape of :data:`REGISTRATION_ARRAYS` as the documentation writes it: ``(n_s,3)``."""
    return "(" + ",".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


def npz_bytes(arrays):
    """The bytes of an uncompressed ``.npz`` archive of ``arrays`` (name -> array)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def registration_bytes(reg, *, with_uv=True):
    """The registration file of ``reg`` (a :class:`~solver.register.Registration`).

    Parameters
    ----------
    reg : Registration
    with_uv : bool, optional
        Add ``uv`` when ``reg`` has UVs (False: leave them out, as when the target has none).

    Returns
    -------
    bytes
    """
    arrays = {name: np.asarray(getattr(reg, name), dtype=dtype)
              for name, (_shape, dtype) in REGISTRATION_ARRAYS.items()}
    if with_uv and reg.uv is not None:
        arrays["uv"] = np.asarray(reg.uv, dtype=np.float64)
    return npz_bytes(arrays)


def read_registration(path, n_s, n_t, m_t):
    """The arrays of a registration file that the transfers read, checked against the meshes.

    Parameters
    ----------
    path : str or Path
    n_s, n_t : int
        Vertices of the source and of the target.
    m_t : int
        Faces of the target.

    Returns
    -------
    dict
        The :data:`TRANSFER_ARRAYS` by name, and those of :data:`OPTIONAL_TRANSFER_ARRAYS`
        the file has.

    Raises
    ------
    LCDError
        The file is missing or unreadable, is not a registration, or was made for other
        meshes (an array's shape, a target face out of range).
    """
    try:
        with np.load(path) as z:
            missing = [k for k in TRANSFER_ARRAYS if k not in z.files]
            if missing:
                raise LCDError(f"{path}: not a registration written by `register` (no "
                               f"{', '.join(missing)})")
            reg = {k: np.asarray(z[k]) for k in TRANSFER_ARRAYS + OPTIONAL_TRANSFER_ARRAYS if k in z.files}
    except (OSError, ValueError) as e:
        if isinstance(e, FileNotFoundError):
            raise LCDError(f"{path}: no such file") from None
        raise LCDError(f"{path}: cannot read the registration ({e})") from None
    sizes = {"n_s": n_s, "n_t": n_t}
    for k in reg:
        shape = tuple(sizes.get(d, d) for d in REGISTRATION_ARRAYS[k][0])
        if reg[k].shape != shape:
            raise LCDError(f"{path}: {k} has shape {reg[k].shape}, but SOURCE and TARGET need "
                           f"{shape}: was it made for these two meshes?")
    f = reg["target_face"]
    if len(f) and (f.min() < 0 or f.max() >= m_t):
        raise LCDError(f"{path}: target_face refers to face {int(f.max())}; TARGET has {m_t} faces")
    return reg

"""The correspondence of the last registrations, kept in memory for the transfers.

``lcd.bake_texture`` and ``lcd.transfer_shape_keys`` read the registration of the source
onto the target. A run of ``lcd.register`` leaves its correspondence here, under a
fingerprint of everything the registration depends on: both meshes' world-space vertices
and triangles, the landmarks and the options. A transfer whose inputs give the same
fingerprint reuses it; anything else (another file, an edited mesh, other options, a new
session) registers again first. Nothing is stored in the .blend.
"""

import hashlib
from collections import OrderedDict

import numpy as np

#: Registrations kept (the most recent ones).
KEEP = 4

_store = OrderedDict()


def fingerprint(V_s, F_s, V_t, F_t, lm_s, lm_t, method, free_unmatched):
    """A digest of a registration's inputs (arrays by value, landmarks by name and value)."""
    h = hashlib.blake2b(digest_size=20)
    for a in (V_s, F_s, V_t, F_t):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    for lm in (lm_s, lm_t):
        h.update(repr(sorted((k, _value(v)) for k, v in lm.items())).encode())
    h.update(f"{method}|{bool(free_unmatched)}".encode())
    return h.hexdigest()


def _value(v):
    """A landmark (vertex id or face point) as plain numbers."""
    if isinstance(v, (int, np.integer)):
        return int(v)
    return (int(v.face), tuple(float(x) for x in v.bary))


def store(key, registration):
    """Keep the arrays the transfers read from a finished registration."""
    _store[key] = {k: np.array(getattr(registration, k)) for k in
                   ("disk_map", "target_disk", "target_face", "target_bary")}
    how = getattr(registration, "carried_by", None)   # how each vertex was placed (pieces)
    _store[key]["carried_by"] = None if how is None else np.array(how)
    _store.move_to_end(key)
    while len(_store) > KEEP:
        _store.popitem(last=False)


def fetch(key):
    """The stored arrays for ``key`` (dict), or None."""
    return _store.get(key)


def clear():
    _store.clear()

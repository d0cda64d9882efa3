"""Errors the add-on raises itself (wrong objects, missing layers, size mismatches).

The solver's own errors (``solver.errors.LCDError``) are caught next to these in the
operators; this module stays import-light so registering the add-on never loads the solver.
"""


class AddonError(Exception):
    """A request the add-on refuses, with a message that names the object and the problem."""

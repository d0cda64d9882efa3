"""The solver's exception family.

Every error the solver raises on bad input or an impossible request derives from
:class:`LCDError`, so callers (the command line, the Blender add-on) catch one type and
show its message, which names the problem and where.
"""


class LCDError(Exception):
    """Base class of every error the solver raises on purpose."""


class MeshError(LCDError, ValueError):
    """A mesh (or mesh file) is unusable: bad shape, values, topology or file."""


class LandmarkError(LCDError, ValueError):
    """Landmarks are malformed, missing, duplicated, on the boundary or out of range."""


class SolveError(LCDError, RuntimeError):
    """The solver could not produce a valid (fold-free, landmark-exact) result."""


class OptionError(LCDError, ValueError):
    """An option has a value that is not one of those accepted (the message names the
    option and lists them)."""

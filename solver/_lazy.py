"""Public names imported on first use (PEP 562), for this package and :mod:`.io`.

A package lists where each of its public names lives; ``import solver`` then costs the
package's own few lines, and ``from solver import register`` imports the registration and
what it needs, nothing else (the command line starts in a fraction of the time).
"""

import sys
from importlib import import_module
from types import ModuleType


class LazyPackage(ModuleType):
    """A package's module type: importing a submodule named like the function it exports
    (``solver.register``, ``solver.io.read_mesh``) binds the package's attribute to the
    function, as an eager ``from .register import register`` did, not to the submodule."""

    def __setattr__(self, name, value):
        if (name in self.__dict__.get("_shadowed", ()) and isinstance(value, ModuleType)
                and value.__name__ == f"{self.__name__}.{name}"):
            value = getattr(value, name)
        super().__setattr__(name, value)


def lazy_exports(package, homes):
    """Make ``package`` (a name in ``sys.modules``) import its public names on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    homes : dict of str to tuple of str
        Module (relative to the package, e.g. ``".register"``) -> the names it exports.

    Returns
    -------
    getattr, dir : callable
        The package's module-level ``__getattr__`` and ``__dir__``.
    """
    module = sys.modules[package]
    home = {name: where for where, names in homes.items() for name in names}

    def __getattr__(name):
        where = home.get(name)
        if where is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(where, package), name)
        setattr(module, name, value)
        return value

    def __dir__():
        return sorted(set(vars(module)) | set(home))

    module._shadowed = frozenset(name for name, where in home.items() if where == f".{name}")
    module.__class__ = LazyPackage
    return __getattr__, __dir__

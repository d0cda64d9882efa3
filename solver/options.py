"""The choices of :func:`solver.register.register`'s options, named once.

Imports nothing heavy: the command line's parser offers them before numpy is loaded.
"""

import numbers

from .errors import OptionError

#: The landmark maps between disks (:mod:`solver.landmark_map`): the extremal map, and
#: the least harmonic energy.
LANDMARK_METHODS = ("teichmuller", "harmonic")

#: The methods of :func:`solver.register.register`: 'fit' (the default) is the
#: Teichmueller map fitted to the surfaces between the landmarks (:mod:`solver.fit`).
METHODS = ("fit",) + LANDMARK_METHODS

#: ``unmatched``: let the unmatched parts take the distortion, or keep the plain map.
UNMATCHED = ("free", "keep")

#: ``workers``: processes for the two disk maps.
WORKERS = ("auto", 1, 2)


def check_choice(option, value, accepted):
    """Raise :class:`~solver.errors.OptionError` unless ``value`` is one of ``accepted``.

    Parameters
    ----------
    option : str
        The option's name, for the message.
    value : object
        What the caller gave: a string for a string choice, an integer (not a bool, not a
        float, not a digit string) for an integer choice; numpy's strings and integers count.
    accepted : tuple of str or int
        The accepted values.
    """
    if isinstance(value, bool) or not any(_same(value, a) for a in accepted):
        names = ", ".join(repr(a) for a in accepted)
        raise OptionError(f"{option} must be one of {names}; got {value!r}")


def _same(value, choice):
    if isinstance(choice, str):
        return isinstance(value, str) and value == choice
    return isinstance(value, numbers.Integral) and value == choice

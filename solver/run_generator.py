"""Drive an iterative solver's generator to the end."""


def run_generator(gen, callback=None):
    """Run `gen` to the end, calling `callback(state)` on every state it yields.

    Parameters
    ----------
    gen : generator
        Yields progress states and returns its result (``StopIteration.value``).
    callback : callable, optional

    Returns
    -------
    The generator's return value.
    """
    while True:
        try:
            state = next(gen)
        except StopIteration as stop:
            return stop.value
        if callback is not None:
            callback(state)

"""What the operators drive: a job whose work is a generator, stepped a slice at a time.

``RegisterJob`` steps the solver's registration, the transfer jobs their registration (when
one has to run) and then their own steps; both are driven the same way, to the end at once
(``execute``, ``run``) or a slice per timer tick (``modal``, ``step``), and cancelled with
``close``. No threads: Blender's Python runs it all between its own events.
"""

import time

import numpy as np


class SteppedJob:
    """The stepping of a job whose ``steps`` generator yields progress and returns the result.

    A subclass sets ``steps`` in its constructor: a generator yielding progress states (with
    ``stage``, ``fraction`` in [0, 1] and optionally ``message``) and returning the job's
    result, which becomes ``result``.
    """

    #: The generator of the job's work (set by the subclass).
    steps = None
    #: The last progress state yielded, None before the first.
    progress = None
    #: The generator's return value once it has finished.
    result = None
    #: Seconds spent inside the generator (the solver), UI ticks excluded.
    solver_seconds = 0.0

    def step(self, budget=0.05):
        """Advance for about ``budget`` seconds; True once the work has finished."""
        if self.result is not None:
            return True
        t0 = time.perf_counter()
        end = t0 + budget
        try:
            while True:
                try:
                    self.progress = next(self.steps)
                except StopIteration as stop:
                    self.result = stop.value
                    return True
                if time.perf_counter() >= end:
                    return False
        finally:
            self.solver_seconds += time.perf_counter() - t0

    def close(self):
        """Stop the work (cancel): nothing was written, nothing is."""
        self.steps.close()

    @property
    def fraction(self):
        """The share of the work done, in [0, 1]."""
        p = self.progress
        return 0.0 if p is None else float(np.clip(getattr(p, "fraction", 0.0) or 0.0, 0.0, 1.0))

    @property
    def stage_text(self):
        """The status line: ``LCD: <stage> <percent>% - <message>``."""
        p = self.progress
        if p is None:
            return "LCD: starting"
        msg = getattr(p, "message", "") or ""
        return f"LCD: {p.stage} {100 * self.fraction:.0f}%" + (f" - {msg}" if msg else "")

    def run(self, log=None):
        """Run to the end, calling ``log(line)`` when the stage or 10% changes."""
        last = None
        while not self.step(0.0):          # one yield at a time
            if log is not None and self.progress is not None:
                key = (self.progress.stage, int(10 * self.fraction))
                if key != last:
                    last = key
                    log(self.stage_text)

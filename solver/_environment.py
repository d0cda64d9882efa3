"""What a Python without the solver's dependencies is told (imports nothing they provide)."""

import sys

#: The packages ``import solver`` needs; the others are imported where they are used.
NEEDED = ("numpy", "scipy")


def missing_dependency(error):
    """Explain a missing dependency (``error``: its ModuleNotFoundError) and stop.

    Run as a command (``python -m solver``, ``lcd``), one line on stderr and exit status 2;
    imported, a ModuleNotFoundError with the same explanation.
    """
    msg = (f"the LCD solver needs the Python package '{error.name}', which this Python "
           f"({sys.executable}) lacks: run it in the project's environment (.venv/bin/python -m "
           "solver ..., created by `make demo` or `make test`), or install the dependencies "
           "(pip install -r requirements.txt, or pip install . for the `lcd` command)")
    command = sys.argv[:1] == ["-m"] or (sys.argv and sys.argv[0].endswith(("/lcd", "\\lcd", "lcd.exe")))
    if command:
        print(f"lcd: error: {msg}", file=sys.stderr, flush=True)
        raise SystemExit(2)
    raise ModuleNotFoundError(msg, name=error.name) from None

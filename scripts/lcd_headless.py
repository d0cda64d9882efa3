"""Run LCD operators on a .blend without a window, in Blender or with the ``bpy`` module.

    blender -b scene.blend --python-exit-code 1 --python scripts/lcd_headless.py -- \\
        --run "bpy.ops.lcd.register(source='A', target='B')" --save
    # the same with the bpy module (pip install bpy==5.0.1, Python 3.11):
    python scripts/lcd_headless.py scene.blend \\
        --run "bpy.ops.lcd.register(source='A', target='B')" --save

Opens SCENE.blend when Blender has not opened it already, makes ``bpy.ops.lcd`` available
(the extension as Blender has it enabled, else the installed one, else this checkout's: the
``bpy`` module loads no extension by itself), runs each ``--run`` statement with ``bpy`` in
scope, and with ``--save`` saves the file (``--save OUT.blend``: as another file). A failing
statement (an operator's error is a ``RuntimeError`` with its message) prints
``lcd_headless: error: ...`` and exits with status 1 without saving.
"""

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
from enable_addon import ensure_addon  # noqa: E402


def _argv():
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="lcd_headless", description=__doc__.split("\n")[0])
    ap.add_argument("blend", nargs="?", help="the .blend to open (in Blender: the one it opened)")
    ap.add_argument("--run", action="append", default=[], metavar="PYTHON",
                    help="a statement to run, bpy in scope (repeatable)")
    ap.add_argument("--save", nargs="?", const="", metavar="OUT.blend",
                    help="save the file when every statement succeeded (OUT.blend: as that file)")
    args = ap.parse_args(_argv() if argv is None else argv)
    import bpy

    if args.blend and Path(bpy.data.filepath or "").resolve() != Path(args.blend).resolve():
        if not Path(args.blend).is_file():
            return _fail(f"{args.blend}: no such .blend file")
        bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
    with tempfile.TemporaryDirectory() as tmp:
        how = ensure_addon(tmp, "lcd_headless")
        print(f"lcd_headless: LCD add-on {how}", flush=True)
        for code in args.run:
            try:
                exec(compile(code, "--run", "exec"), {"bpy": bpy, "__name__": "__lcd_headless__"})
            except Exception as e:  # the operator's report, or the statement's own error
                return _fail(f"{code}: {' '.join(str(e).split()) or type(e).__name__}")
        if args.save is not None:
            if args.save:
                bpy.ops.wm.save_as_mainfile(filepath=str(Path(args.save).resolve()), check_existing=False)
            elif bpy.data.filepath:
                bpy.ops.wm.save_mainfile()
            else:
                return _fail("--save: the scene has no file yet; give --save OUT.blend")
            print(f"lcd_headless: saved {bpy.data.filepath}", flush=True)
    return 0


def _fail(message):
    print(f"lcd_headless: error: {message}", file=sys.stderr, flush=True)
    return 1


if __name__ == "__main__":
    status = main()
    if status:
        sys.exit(status)  # (Blender exits with it under --python-exit-code 1)

"""Enable the add-on from this checkout in the running bpy, the way Blender loads an
extension: a local extension repository in `tmp` whose `lcd` entry links to the checkout.
Used by the demo, the benchmarks and the headless scripts (the tests have their own
fixture); :func:`ensure_addon` takes the installed extension when there is one."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def enable_addon(tmp, repo_module):
    """Enable the add-on as ``bl_ext.<repo_module>.lcd``; returns that package name."""
    import addon_utils
    import bpy

    (Path(tmp) / "lcd").symlink_to(REPO, target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(name=repo_module, module=repo_module,
                                                 custom_directory=str(tmp), source="USER")
    package = f"bl_ext.{repo_module}.lcd"
    if addon_utils.enable(package, default_set=True, handle_error=None) is None:
        raise SystemExit(f"{repo_module}: the add-on failed to enable")
    return package


def ensure_addon(tmp, repo_module="lcd_checkout"):
    """Make ``bpy.ops.lcd`` available: already there (Blender with the extension enabled),
    the installed extension (``bl_ext.user_default.lcd``) enabled, or this checkout's
    (:func:`enable_addon`). Returns how: 'enabled', 'installed' or 'checkout'."""
    import addon_utils
    import bpy

    if hasattr(bpy.ops, "lcd") and "register" in dir(bpy.ops.lcd):
        return "enabled"
    try:
        if addon_utils.enable("bl_ext.user_default.lcd", default_set=False, handle_error=None):
            return "installed"
    except Exception:  # not installed there: this checkout's
        pass
    enable_addon(tmp, repo_module)
    return "checkout"

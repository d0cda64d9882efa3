"""Build the LCD Blender extension: one zip per platform, with the solver's wheels bundled.

    python scripts/build_extension.py --out DIR [--platforms linux-x64,windows-x64] [--offline]

1. Downloads (``pip download --only-binary=:all: --no-deps``, one call per platform) the
   wheels the solver needs at run time for CPython 3.11 on each platform into ``./wheels`` (git-ignored, a cache: a
   rebuild with the same pins needs no network). The set is scipy, clarabel, cvxpy,
   threadpoolctl and cholespy (pinned in requirements.txt) plus their run-time dependencies found in the wheels'
   METADATA, recursively, at the versions installed in this environment (the ones the tests
   run with). Never numpy (Blender ships it) nor setuptools (osqp lists it, but uses it
   only to compile generated code, never when solving).
2. Writes the manifest's ``wheels`` list (in the repository for a build of every platform;
   a subset build writes it only into its staging copy, ``build/extension``).
3. Builds with Blender's own builder (``blender_ext.py build --split-platforms``, shipped
   inside the bpy module, or ``--blender`` to use a Blender binary), validates the source
   tree and every zip with its ``validate``, and fails if a zip exceeds 100 MB.
"""

import argparse
import glob
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WHEELS = ROOT / "wheels"
MANIFEST = ROOT / "blender_manifest.toml"
INDEX = WHEELS / "index.json"
MAX_ZIP_BYTES = 100 * 1024 * 1024
PYTHON_VERSION = "3.11"

ROOTS = ("scipy", "clarabel", "cvxpy", "threadpoolctl", "cholespy")
EXCLUDED = {
    "numpy": "Blender ships numpy",
    "setuptools": "osqp needs it only to compile generated C code, never to solve",
}

# pip --platform tags per Blender platform (pip picks the best wheel among them).
PLATFORM_TAGS = {
    "linux-x64": [f"manylinux_2_{m}_x86_64" for m in range(28, 16, -1)]
                 + ["manylinux2014_x86_64", "manylinux2010_x86_64", "manylinux1_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_12_0_arm64"],     # pip also accepts older macOS and universal2
    "macos-x64": ["macosx_12_0_x86_64"],
}
MARKER_ENV = {
    "linux-x64": dict(sys_platform="linux", platform_system="Linux", platform_machine="x86_64",
                      os_name="posix"),
    "windows-x64": dict(sys_platform="win32", platform_system="Windows", platform_machine="AMD64",
                        os_name="nt"),
    "macos-arm64": dict(sys_platform="darwin", platform_system="Darwin", platform_machine="arm64",
                        os_name="posix"),
    "macos-x64": dict(sys_platform="darwin", platform_system="Darwin", platform_machine="x86_64",
                      os_name="posix"),
}


def _packaging():
    try:
        from packaging.requirements import Requirement
        from packaging.utils import canonicalize_name
    except ImportError:                                  # pip vendors it
        from pip._vendor.packaging.requirements import Requirement
        from pip._vendor.packaging.utils import canonicalize_name
    return Requirement, canonicalize_name


Requirement, canonical = _packaging()


def log(msg):
    print(f"build_extension: {msg}", flush=True)


def pinned_versions():
    """name -> version from requirements.txt (``name==version`` lines)."""
    pins = {}
    for line in (ROOT / "requirements.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)\s*==\s*([A-Za-z0-9_.\-+!]+)", line)
        if m:
            pins[canonical(m.group(1))] = m.group(2)
    return pins


def choose_version(name, specifier, pins):
    """Pinned version, else the installed one if it satisfies ``specifier``, else None (pip picks)."""
    if name in pins:
        return pins[name]
    try:
        v = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None
    return v if (not specifier or specifier.contains(v, prereleases=True)) else None


def wheel_requirements(path, env):
    """Run-time requirement names (and specifiers) of a wheel, markers evaluated for env."""
    with zipfile.ZipFile(path) as z:
        meta = next(n for n in z.namelist() if re.fullmatch(r"[^/]+\.dist-info/METADATA", n))
        text = z.read(meta).decode("utf-8", "replace")
    lines = []
    for line in text.splitlines():
        if line == "":          # end of the headers
            break
        if line.startswith("Requires-Dist:"):
            lines.append(line.split(":", 1)[1].strip())
    return _requirements(lines, env)


def installed_requirements(name, env):
    """The same for the distribution ``name`` installed here (what its wheel will say when
    the version is the same), or None when it is not installed."""
    try:
        lines = importlib.metadata.requires(name)
    except importlib.metadata.PackageNotFoundError:
        return None
    return _requirements(lines or [], env)


def _requirements(lines, env):
    out = []
    for line in lines:
        req = Requirement(line)
        if req.marker is not None and not req.marker.evaluate({**env, "extra": ""}):
            continue
        out.append((canonical(req.name), req.specifier))
    return out


def wheel_name_version(filename):
    parts = Path(filename).name.split("-")
    return canonical(parts[0]), parts[1]


def pip_download(specs, tags, dest):
    """Download the wheels of the requirements ``specs`` for the given platform tags, in one
    ``pip download`` call.

    Returns ``(files, missing)``: name -> wheel filename, and None; or ``({}, spec)`` when pip
    finds no wheel for ``spec`` (pip fails the whole call then).
    """
    cmd = [sys.executable, "-m", "pip", "download", "--only-binary=:all:", "--no-deps",
           "--python-version", PYTHON_VERSION, "--implementation", "cp", "--dest", str(dest),
           "--disable-pip-version-check", "--progress-bar", "off"]
    for t in tags:
        cmd += ["--platform", t]
    cmd += specs
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        m = re.search(r"No matching distribution found for (\S+)", r.stderr)
        if m and m.group(1) in specs:
            return {}, m.group(1)
        raise SystemExit(f"build_extension: pip download {' '.join(specs)} for {tags[0]} failed:\n{r.stderr}")
    # pip names each file it saved or found already downloaded (the cache makes rebuilds offline).
    files = {}
    for fn in re.findall(r"(?:File was already downloaded|Saved) (\S+\.whl)", r.stdout + r.stderr):
        files[wheel_name_version(fn)[0]] = Path(fn).name
    asked = {canonical(Requirement(spec).name) for spec in specs}
    if not asked <= set(files):
        raise SystemExit(f"build_extension: pip download named no wheel for "
                         f"{', '.join(sorted(asked - set(files)))}:\n{r.stdout}")
    return files, None


def planned(names, env, pins, wanted):
    """Add to ``wanted`` (name -> the specifier of the first dependant, None for a root)
    ``names`` and their run-time dependencies, recursively, as the installed distributions
    list them (breadth first, numpy and setuptools left out)."""
    todo = [(canonical(n), spec) for n, spec in names]
    while todo:
        name, spec = todo.pop(0)
        if name in wanted or name in EXCLUDED:
            continue
        wanted[name] = spec
        version = choose_version(name, spec, pins)
        if version is not None and version == _installed_version(name):
            todo += installed_requirements(name, env) or []
    return wanted


def _installed_version(name):
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def resolve_platform(platform, pins, offline, cache):
    """The wheel files (names in ./wheels) for one platform, downloading what is missing:
    every wheel in one ``pip download`` call (the set planned from the installed
    distributions' requirements), another only when pip has no wheel at the installed
    version (then the newest the dependant allows) or a wheel needs what was not planned."""
    env = {"python_version": PYTHON_VERSION, "python_full_version": PYTHON_VERSION + ".0",
           "implementation_name": "cpython", "platform_python_implementation": "CPython",
           **MARKER_ENV[platform]}
    key = json.dumps({"pins": pins, "roots": ROOTS, "excluded": sorted(EXCLUDED)}, sort_keys=True)
    cached = cache.get(platform)
    if cached and cached.get("key") == key and all((WHEELS / f).exists() for f in cached["files"]):
        return cached["files"]
    if offline:
        raise SystemExit(f"build_extension: --offline but no complete wheel cache for {platform}")
    wanted = planned([(n, None) for n in ROOTS], env, pins, {})
    newest = set()  # names whose installed version has no wheel here (e.g. scs 3.3.2 on macOS x64)
    seen = {}
    while len(seen) < len(wanted):
        specs = {}
        for name, spec in wanted.items():
            version = None if name in newest else choose_version(name, spec, pins)
            if name not in seen:
                specs[f"{name}=={version}" if version else f"{name}{spec or ''}"] = name
        files, missing = pip_download(list(specs), PLATFORM_TAGS[platform], WHEELS)
        if missing is not None:
            name = specs[missing]
            if name in pins or name in newest:
                raise SystemExit(f"build_extension: no {missing} wheel for {platform}")
            newest.add(name)
            continue
        for name, fn in files.items():
            seen[name] = fn
            version = choose_version(name, wanted[name], pins)
            log(f"{platform}: {fn}" + ("" if version and wheel_name_version(fn)[1] == version
                                       else f"  (no {name} {version} wheel here; newest allowed)"))
            planned(wheel_requirements(WHEELS / fn, env), env, pins, wanted)
    files = sorted(seen.values())
    cache[platform] = {"key": key, "files": files}
    return files


def manifest_with(text, files, platforms):
    """The manifest text with its ``wheels`` and ``platforms`` lists replaced."""
    body = "".join(f'  "./wheels/{f}",\n' for f in files)
    text, n = re.subn(r"(?ms)^wheels = \[.*?^\]", "wheels = [\n" + body + "]", text)
    if n != 1:
        raise SystemExit("build_extension: blender_manifest.toml has no 'wheels = [' ... ']' block")
    plat = "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]"
    text, n = re.subn(r"(?m)^platforms = \[.*\]$", plat, text)
    if n != 1:
        raise SystemExit("build_extension: blender_manifest.toml has no one-line 'platforms = [...]'")
    return text


STAGE_SKIP = {".git", ".venv", "wheels", "out", "build", "dist", "__pycache__", ".pytest_cache"}


def stage_tree(stage, files, manifest_text):
    """Copy the repository (minus VCS, venv, caches, outputs) and the wheels into ``stage``.

    The builder then applies the manifest's ``paths_exclude_pattern`` to this copy, so what
    goes into the zip is decided by the manifest exactly as for a build in place.
    """
    if stage.exists():
        shutil.rmtree(stage)
    shutil.copytree(ROOT, stage, ignore=lambda d, names: [n for n in names if n in STAGE_SKIP])
    (stage / "wheels").mkdir()
    for f in files:
        try:
            os.link(WHEELS / f, stage / "wheels" / f)
        except OSError:
            shutil.copy2(WHEELS / f, stage / "wheels" / f)
    (stage / "blender_manifest.toml").write_text(manifest_text)


def share_universal2(per_platform):
    """Use one macOS universal2 wheel for both macOS platforms when either picked it.

    Blender puts a universal2 wheel in both macOS zips; if the other macOS platform had its
    own wheel of that package, its zip would carry two copies.
    """
    mac = [p for p in per_platform if p.startswith("macos-")]
    universal = {wheel_name_version(f)[0]: f for p in mac for f in per_platform[p]
                 if f.endswith("universal2.whl")}
    out = dict(per_platform)
    for p in mac:
        out[p] = sorted(universal.get(wheel_name_version(f)[0], f) for f in per_platform[p])
    return out


def builder_module(args):
    """Blender's blender_ext.py loaded as a module (for its wheel-platform rules), or None."""
    script = args.blender_ext or blender_ext_script()
    if script is None:
        return None
    spec = importlib.util.spec_from_file_location("_blender_ext", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check_split(mod, files, per_platform):
    """Every platform's zip gets exactly the wheels resolved for it, one per package."""
    if mod is None:
        return
    for platform, want in per_platform.items():
        got = [f for f in files
               if mod.blender_platform_compatible_with_wheel_platform_from_filepath(platform, f)]
        if sorted(got) != sorted(want):
            raise SystemExit(f"build_extension: the {platform} zip would get {sorted(got)}, "
                             f"expected {sorted(want)}")
        names = [wheel_name_version(f)[0] for f in got]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SystemExit(f"build_extension: the {platform} zip would get two wheels of {dup}")


def blender_ext_script():
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return None
    base = Path(spec.origin).parent
    found = sorted(glob.glob(str(base / "*" / "scripts" / "addons_core" / "bl_pkg" / "cli"
                                 / "blender_ext.py")))
    return found[-1] if found else None


def builder_command(args):
    if args.blender:
        return [args.blender, "--factory-startup", "--command", "extension"]
    script = args.blender_ext or blender_ext_script()
    if script is None:
        raise SystemExit("build_extension: Blender's blender_ext.py not found; install bpy "
                         "(pip install bpy==5.0.1) or pass --blender / --blender-ext")
    return [sys.executable, script]


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    out = (r.stdout + r.stderr).strip()
    if r.returncode != 0:
        raise SystemExit(f"build_extension: {' '.join(map(str, cmd))} failed:\n{out}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="directory for the zips")
    ap.add_argument("--platforms", default=",".join(PLATFORM_TAGS),
                    help="comma-separated subset of " + ", ".join(PLATFORM_TAGS))
    ap.add_argument("--offline", action="store_true", help="use only the ./wheels cache")
    ap.add_argument("--blender", help="a Blender binary to build with (default: bpy's builder)")
    ap.add_argument("--blender-ext", help="path of blender_ext.py")
    args = ap.parse_args(argv)

    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        raise SystemExit(f"build_extension: unknown platform {unknown[0]!r}; "
                         f"choose from {', '.join(PLATFORM_TAGS)}")
    WHEELS.mkdir(exist_ok=True)
    cache = json.loads(INDEX.read_text()) if INDEX.exists() else {}
    pins = pinned_versions()
    per_platform = {p: resolve_platform(p, pins, args.offline, cache) for p in platforms}
    INDEX.write_text(json.dumps(cache, indent=1, sort_keys=True))
    per_platform = share_universal2(per_platform)
    files = sorted({f for fs in per_platform.values() for f in fs})
    check_split(builder_module(args), files, per_platform)
    manifest = manifest_with(MANIFEST.read_text(), files, platforms)
    if set(platforms) == set(PLATFORM_TAGS) and manifest != MANIFEST.read_text():
        MANIFEST.write_text(manifest)          # the full build records its wheels in the repo
    stage = ROOT / "build" / "extension"
    stage_tree(stage, files, manifest)

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    tool = builder_command(args)
    log(run(tool + ["validate", str(stage)]).splitlines()[-1])
    for old in out.glob("lcd-*.zip"):
        old.unlink()
    log(run(tool + ["build", "--split-platforms", "--source-dir", str(stage),
                    "--output-dir", str(out)]).splitlines()[-1])
    zips = sorted(out.glob("lcd-*.zip"))
    if len(zips) != len(platforms):
        raise SystemExit(f"build_extension: expected {len(platforms)} zips, got "
                         f"{[z.name for z in zips]}")
    too_big = []
    for z in zips:
        run(tool + ["validate", str(z)])
        size = z.stat().st_size
        log(f"{z.name}: {size / 1e6:.1f} MB, validated")
        if size > MAX_ZIP_BYTES:
            too_big.append(f"{z.name} ({size / 1e6:.1f} MB)")
    if too_big:
        raise SystemExit("build_extension: over the 100 MB limit: " + ", ".join(too_big))
    return zips


if __name__ == "__main__":
    main()

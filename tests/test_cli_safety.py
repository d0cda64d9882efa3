"""The command line never loses data: outputs that are inputs, folders, devices or misnamed
are refused before any work; ``--out-mesh`` writes the morph as OBJ; an interrupt (Ctrl-C,
SIGTERM) at any moment leaves no partial output, no temporary file and no worker process;
two runs writing the same files at once leave one whole result.

Most run ``solver.cli.main`` in this process (fast); the interrupts need a real process.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import GOOD_LM, REPO, disk_mesh, write_obj

from solver import cli
from solver.io.read_mesh import read_mesh
from solver.transfer import transfer_positions



@pytest.fixture
def files(tmp_path):
    Vs, Fs = disk_mesh(5, jitter=0.2, seed=1)
    Vt, Ft = disk_mesh(5, z=lambda x, y: 0.2 * x * y, jitter=0.2, seed=2)
    uv_t = 0.5 + 0.4 * Vt[:, [1, 0]]
    src = write_obj(tmp_path / "src.obj", Vs, Fs)
    tgt = write_obj(tmp_path / "tgt.obj", Vt, Ft, uv_t, Ft)
    a = tmp_path / "A.json"
    a.write_text(json.dumps(GOOD_LM))
    return tmp_path, src, tgt, a


def register(files, *extra):
    tmp, src, tgt, a = files
    return ["register", str(src), str(tgt), "--source-landmarks", str(a), "--target-landmarks",
            str(a), "--quiet", *map(str, extra)]


def snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def refused(capsys, argv, *words):
    """main(argv) exits 2 with one line holding the words."""
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("lcd: error: "), (rc, err)
    for w in words:
        assert w in err[0], (w, err[0])
    return err[0]


def test_an_output_that_is_an_input_is_refused_and_the_input_kept(files, capsys):
    tmp, src, tgt, a = files
    before = snapshot(tmp)
    refused(capsys, register(files, "--out", tmp / "R.npz", "--summary", a), "--summary", "input", str(a))
    refused(capsys, register(files, "--out", tmp / "sub" / ".." / "A.json"), "--out")  # any spelling
    (tmp / "link.npz").symlink_to(a)
    refused(capsys, register(files, "--out", tmp / "link.npz"), "input")
    os.link(src, tmp / "hard.obj")
    refused(capsys, register(files, "--out", tmp / "R.npz", "--out-mesh", tmp / "hard.obj"), "--out-mesh", "input")
    refused(capsys, ["disk", str(src), "--out", str(src)], "--out")
    (tmp / "old.npz").write_bytes(b"an earlier result")
    (tmp / "S.json").symlink_to(tmp / "old.npz")
    refused(capsys, register(files, "--out", tmp / "old.npz", "--summary", tmp / "S.json"), "same file")
    for name in ("hard.obj", "link.npz", "old.npz", "S.json"):
        (tmp / name).unlink()
    assert snapshot(tmp) == before  # every input as it was, nothing written


def _never_replace_devices(monkeypatch):
    """A version of the command line that would write there must not break the machine's
    /dev/null (as root it did: renamed a file over it) while this test fails on it."""
    real = os.replace

    def replace(src, dst, *a, **k):
        if os.path.abspath(dst).startswith("/dev/"):
            raise PermissionError(1, "the test forbids replacing a device", str(dst))
        return real(src, dst, *a, **k)
    monkeypatch.setattr(os, "replace", replace)


def test_folders_devices_and_fifos_are_refused(files, capsys, monkeypatch):
    tmp, *_ = files
    _never_replace_devices(monkeypatch)
    refused(capsys, register(files, "--out", "/dev/null"), "/dev/null", "not a file")
    fifo = tmp / "pipe.npz"
    os.mkfifo(fifo)
    refused(capsys, register(files, "--out", fifo), "FIFO")
    assert fifo.is_fifo()  # not replaced by a file
    (tmp / "dir.npz").mkdir()
    refused(capsys, register(files, "--out", tmp / "dir.npz"), "folder")


def test_an_extension_that_is_not_written_is_refused(files, capsys):
    tmp, *_ = files
    line = refused(capsys, register(files, "--out", tmp / "result.obj"), ".npz", "--out-mesh")
    assert "result.obj" in line
    refused(capsys, register(files, "--out", tmp / "R.npz", "--summary", tmp / "S.txt"), ".json")
    refused(capsys, register(files, "--out", tmp / "R.npz", "--out-mesh", tmp / "M.ply"), ".obj")
    assert not [p for p in tmp.iterdir() if p.suffix in (".npz", ".txt", ".ply")]


def test_out_mesh_writes_the_morph_with_the_target_uvs(files, capsys):
    tmp, src, tgt, a = files
    assert cli.main(register(files, "--out", tmp / "R.npz", "--out-mesh", tmp / "M.obj")) == 0
    m, s, t = read_mesh(tmp / "M.obj"), read_mesh(src), read_mesh(tgt)
    with np.load(tmp / "R.npz") as z:
        P = transfer_positions(t.V, t.F, z["target_face"], z["target_bary"])
        uv = z["uv"]
    assert np.array_equal(m.F, s.F)
    assert np.abs(m.V - P).max() < 1e-9
    assert np.abs(m.uv - uv).max() < 1e-9


def test_bake_outputs_follow_the_same_rules(files, capsys, monkeypatch):
    from solver.io.read_image import png_bytes

    _never_replace_devices(monkeypatch)
    tmp, src, tgt, a = files
    res = tmp / "R.npz"
    assert cli.main(register(files, "--out", res)) == 0
    t = read_mesh(tgt)
    (tmp / "shapes").mkdir()
    shape = write_obj(tmp / "shapes" / "src.obj", t.V, t.F)  # a target shape named like the source
    img = tmp / "tex.png"
    img.write_bytes(png_bytes(np.ones((4, 4, 4))))
    before = snapshot(tmp)
    bake = ["bake", str(src), str(tgt), str(res)]
    # into the source's own folder, shape 'src' would overwrite the source
    refused(capsys, bake + ["--target-shapes", str(shape), "--out-shapes", str(tmp)], "--out-shapes", "input")
    refused(capsys, bake + ["--image", str(img), "--out", str(img)], "--out", "input")
    refused(capsys, bake + ["--image", str(img), "--out", str(tmp / "baked.jpg")], ".png")
    refused(capsys, bake + ["--image", str(img), "--out", "/dev/null"], "not a file")
    assert snapshot(tmp) == before


# --------------------------------------------------------------------------- interrupts

# The command run by the interrupt tests: a register whose write (or rename) sends the
# process SIGTERM partway (the hook is armed by the environment variable).
_HOOKED = r"""
import os, signal, sys
sys.path.insert(0, {repo!r})
when = os.environ["LCD_TEST_SIGNAL_AT"]
real_fsync, real_replace = os.fsync, os.replace
calls = []
def fsync(fd):
    real_fsync(fd)
    calls.append("fsync")
    if when == "write" and calls.count("fsync") == 2:
        os.kill(os.getpid(), signal.SIGTERM)
def replace(a, b):
    real_replace(a, b)
    calls.append("replace")
    if when == "rename" and calls.count("replace") == 1:
        os.kill(os.getpid(), signal.SIGTERM)
os.fsync, os.replace = fsync, replace  # what solver.io.write_outputs calls
from solver.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _run_hooked(files, when, out):
    argv = register(files, "--out", out / "R.npz", "--summary", out / "S.json")
    return subprocess.run([sys.executable, "-c", _HOOKED.format(repo=str(REPO)), *argv], cwd=REPO,
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "LCD_TEST_SIGNAL_AT": when})


def test_sigterm_while_writing_leaves_nothing(files):
    out = files[0] / "out"
    out.mkdir()
    p = _run_hooked(files, "write", out)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert "interrupted (SIGTERM); nothing written" in p.stderr
    assert list(out.iterdir()) == []  # no output, no .tmp


def test_sigterm_while_renaming_lands_after_every_file_is_in_place(files):
    out = files[0] / "out"
    out.mkdir()
    p = _run_hooked(files, "rename", out)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert "the outputs had been written" in p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["R.npz", "S.json"]
    json.loads((out / "S.json").read_text())
    with np.load(out / "R.npz") as z:
        assert "target_face" in z.files


def _children(pid):
    """Live (not zombie) processes whose parent is ``pid``."""
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                kids.append(int(d))
    return kids


def _alive(pid):
    try:
        stat = open(f"/proc/{pid}/stat").read()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and fork")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupt_while_the_worker_maps_the_target_ends_it(tmp_path, sig):
    """--workers 2: the target's disk map runs in a forked worker while the source's runs;
    the signal arrives then. The command exits at once, writes nothing, and the worker is
    gone (it was left running for a minute, and SIGTERM left a temporary file, before)."""
    Vs, Fs = disk_mesh(40, jitter=0.2, seed=1)  # 4921 vertices: long enough to catch
    src = write_obj(tmp_path / "s.obj", Vs, Fs)
    a = tmp_path / "A.json"
    a.write_text(json.dumps(GOOD_LM))
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "solver", "register", str(src), str(src),
                          "--source-landmarks", str(a), "--target-landmarks", str(a),
                          "--out", str(out / "R.npz"), "--workers", "2"],
                         cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        seen = ""
        while "[source_disk]" not in seen and p.poll() is None:
            seen += _read_for(p.stderr, 1, line=True)
        kids = _children(p.pid)
        assert kids, "no worker process running"
        p.send_signal(sig)
        rc = p.wait(timeout=30)
        err = _read_for(p.stderr, 5)  # (an orphaned worker would hold the pipe open)
    finally:
        if p.poll() is None:
            p.kill()
        for k in _children(p.pid) + [k for k in locals().get("kids", []) if _alive(k)]:
            os.kill(k, signal.SIGKILL)  # never leave one behind, even when the test fails
    assert rc == 128 + sig, err
    assert "nothing written" in err
    deadline = time.time() + 5
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_alive(k) for k in kids), "the worker outlived the command"
    assert list(out.iterdir()) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl")
def test_a_worker_dies_with_a_caller_killed_without_clean_up(tmp_path):
    code = (f"import sys, time; sys.path.insert(0, {str(REPO)!r}); from solver import worker; "
            "job = worker.start(time.sleep, 60); print(job.process.pid, flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        kid = int(_read_for(p.stdout, 30, line=True).split()[0])
        assert _alive(kid)
        p.kill()  # SIGKILL: no clean-up runs in the caller
        p.wait()
        deadline = time.time() + 5
        while _alive(kid) and time.time() < deadline:
            time.sleep(0.05)
        assert not _alive(kid)
    finally:
        for k in _children(p.pid):
            os.kill(k, signal.SIGKILL)
        p.kill()
        p.wait()


def _read_for(stream, seconds, line=False):
    """What a pipe gives within ``seconds`` (up to a line's end, or up to the pipe's)."""
    import select

    out, end = "", time.time() + seconds
    fd = stream.fileno()
    while time.time() < end:
        ready, _, _ = select.select([fd], [], [], max(0.0, end - time.time()))
        if not ready:
            break
        chunk = os.read(fd, 65536).decode()
        if not chunk:
            break
        out += chunk
        if line and "\n" in out:
            return out
    return out


def _landmark_exact_for(npz, lm_s, lm_t):
    """Whether the registration ``npz`` maps the source landmarks onto those targets."""
    with np.load(npz) as z:
        W, Q = z["disk_map"], z["target_disk"]
    return all(np.linalg.norm(W[lm_s[k]] - Q[lm_t[k]]) < 1e-9 for k in lm_s)


def test_two_runs_writing_the_same_outputs_at_once_leave_one_whole_result(files):
    """Two commands with different landmarks write the same --out and --summary at once:
    each file is whole and is one run's (its landmarks exact), and nothing else is left."""
    tmp = files[0]
    other = {**GOOD_LM, "d": 28}
    b = tmp / "B.json"
    b.write_text(json.dumps(other))
    out = tmp / "out"
    out.mkdir()
    _, src, tgt, a = files
    runs = [subprocess.Popen([sys.executable, "-m", "solver", "register", str(src), str(tgt), "--source-landmarks",
                              str(lm), "--target-landmarks", str(lm), "--out", str(out / "R.npz"), "--summary",
                              str(out / "S.json"), "--quiet", "--workers", "1"], cwd=REPO, stderr=subprocess.PIPE,
                             text=True) for lm in (a, b)]
    for p in runs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
        p.stderr.close()
    assert sorted(x.name for x in out.iterdir()) == ["R.npz", "S.json"]
    assert _landmark_exact_for(out / "R.npz", GOOD_LM, GOOD_LM) != _landmark_exact_for(out / "R.npz", other, other)
    assert sorted(json.loads((out / "S.json").read_text())["landmark_names"]) == sorted(GOOD_LM)


#: Where the runs of the test below are stopped: before the command starts, and at the
#: How ``lcd`` starts (the script pip writes for the console entry point), and ``python -m``.
ENTRY_POINTS = {"lcd": ["-c", "import sys; from solver.entry import console; sys.exit(console())"],
                "python -m solver": ["-m", "solver"]}


def _mapped(pid, name):
    """Whether a shared library whose path holds ``name`` is mapped in process ``pid``."""
    try:
        return name in open(f"/proc/{pid}/maps").read()
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
@pytest.mark.parametrize("entry", ENTRY_POINTS)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_while_python_imports_numpy_gives_one_line(files, sig, entry):
    """The signal lands while numpy is being loaded (its core library mapped, the command not
    started): status 128 + n, one line, nothing written, no traceback (SIGTERM killed the
    process the default way and Ctrl-C printed a traceback, before)."""
    out = files[0] / "out"
    out.mkdir()
    argv = register(files, "--out", out / "R.npz", "--summary", out / "S.json", "--workers", "1")
    p = subprocess.Popen([sys.executable, *ENTRY_POINTS[entry], *argv], cwd=REPO, stderr=subprocess.PIPE)
    try:
        while p.poll() is None and not _mapped(p.pid, "_multiarray_umath"):
            pass
        assert p.poll() is None, "the command ended before numpy was loaded"
        p.send_signal(sig)
        rc, err = p.wait(timeout=60), p.stderr.read().decode()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stderr.close()
    name = signal.Signals(sig).name
    assert rc == 128 + sig and err == f"lcd: error: interrupted ({name}); nothing written\n", (rc, err)
    assert list(out.iterdir()) == []


#: progress line of each stage (the signal lands in it or just after it).
STOP_AT = ["start", "validate", "teichmuller", "fit", "unfold", "done"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
def test_sigterm_at_any_moment_leaves_nothing_or_everything(files):
    """SIGTERM at every stage of a run (and one never stopped), the runs side by side: each
    ends with status 143 and nothing written, or all outputs whole (stopped too late, or
    while they were renamed), or status 0; no temporary file and no process of its own is
    left. (A signal before Python has run the entry point's first lines kills it the default
    way, before it has read anything.)"""
    runs = []
    for i, stage in enumerate(STOP_AT + [None]):
        out = files[0] / f"out{i}"
        out.mkdir()
        argv = [x for x in register(files, "--out", out / "R.npz", "--summary", out / "S.json", "--workers", "1")
                if x != "--quiet"]  # the progress lines tell the stages
        p = subprocess.Popen([sys.executable, "-m", "solver", *argv],
                             cwd=REPO, stderr=subprocess.PIPE)
        os.set_blocking(p.stderr.fileno(), False)
        runs.append({"stage": stage, "out": out, "p": p, "err": ""})
    try:
        runs[0]["p"].send_signal(signal.SIGTERM)
        deadline = time.time() + 300
        while any(r["p"].poll() is None for r in runs) and time.time() < deadline:
            for r in runs:
                r["err"] += _read_now(r["p"].stderr)
                if r["stage"] and f"[{r['stage']}]" in r["err"] and r["p"].poll() is None:
                    r["p"].send_signal(signal.SIGTERM)
                    r["stage"] = None
            time.sleep(0.002)
        for r in runs:
            rc, out = r["p"].wait(timeout=60), r["out"]
            err = r["err"] + _read_now(r["p"].stderr)
            names = sorted(x.name for x in out.iterdir())
            assert names in ([], ["R.npz", "S.json"]), (names, err)
            assert not _children(r["p"].pid)
            if rc == -signal.SIGTERM:  # before the entry point's first lines
                assert names == [] and err == "", err
                continue
            assert rc in (0, 128 + signal.SIGTERM), (rc, err)
            if names:
                json.loads((out / "S.json").read_text())
                assert _landmark_exact_for(out / "R.npz", GOOD_LM, GOOD_LM)
            if rc:
                assert ("nothing written" in err) == (names == []), err
            r["rc"], r["names"] = rc, names
    finally:
        for r in runs:
            if r["p"].poll() is None:
                r["p"].kill()
                r["p"].wait()
            r["p"].stderr.close()
    stopped = [r for r in runs if r.get("rc") == 128 + signal.SIGTERM and not r["names"]]
    assert len(stopped) >= len(STOP_AT) // 2 and runs[-1]["rc"] == 0


def _read_now(stream):
    """What a non-blocking pipe holds now, decoded."""
    try:
        return (os.read(stream.fileno(), 65536) or b"").decode(errors="replace")
    except BlockingIOError:
        return ""

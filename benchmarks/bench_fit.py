"""Our methods, the closest-point baseline and the peers side by side on every pair.

Runs in the project's environment. For every pair of ``benchmarks/pairs.py``:

- ours: every method in ``solver.register.METHODS`` (a method added there is measured
  without touching this file), through ``solver.register`` with its defaults;
- ``baseline``: a similarity fit on the landmarks, then the closest target point
  (``benchmarks/register_baseline.py``);
- the peers, read from ``out/bench/peers/<pair>_<peer>.npz`` where
  ``benchmarks/bench_peers.py`` (run in the peers' environment) wrote them.

and prints one table: the error at the scored points (mean, median, 90th percentile, in
units of the target's outer-eye distance: ``pairs.score``), flipped and degenerate
triangles and the share of the target covered twice or more (``pairs.quality``), the
landmark error relative to the target's diagonal, and seconds, wall clock and CPU (ours and
the baseline: medians of ``--repeat`` runs here; the peers: medians of theirs; CPU time
counts every thread and the registration's worker process, ``pairs.timed``). The two pairs the
methods are tuned on are marked ``tuned``, the others ``held out``. The table also goes to
``out/bench/fit.json``.

Usage: ``make bench-peers`` (peers first, then this), or alone::

    .venv/bin/python benchmarks/bench_fit.py [--pairs ict_smile ict_sfm] [--repeat 3]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import pairs  # noqa: E402
import solver  # noqa: E402
from register_baseline import closest_point_baseline  # noqa: E402
from solver.register import METHODS  # noqa: E402

PEERS_DIR = pairs.REPO / "out" / "bench" / "peers"
PEER_ORDER = ("meshmonk", "meshmonk_rigid", "meshmonk_face", "amberg", "sumner")
COLUMNS = ("mean", "median", "p90", "flipped", "degenerate", "covered2", "landmark", "seconds", "cpu_seconds")


def results(pair, repeat):
    """(name, positions, clock, extra) for every method measured on a loaded pair; clock:
    ``seconds`` and ``cpu_seconds`` (medians, :func:`pairs.timed`)."""
    s, t = pair.source, pair.target
    for method in METHODS:
        reg, clock = pairs.timed(lambda: solver.register(s.V, s.F, t.V, t.F, pair.landmarks_s,
                                                         pair.landmarks_t, method=method), repeat)
        yield method, reg.positions, clock, {"surface_folds": reg.summary["surface_folds"]}
    names = sorted(set(pair.landmarks_s) & set(pair.landmarks_t))
    lm_s = s.V[[pair.landmarks_s[n] for n in names]]
    lm_t = t.V[[pair.landmarks_t[n] for n in names]]
    P, clock = pairs.timed(lambda: closest_point_baseline(s.V, t.V, t.F, lm_s, lm_t), repeat)
    yield "baseline", P, clock, {}
    for peer in PEER_ORDER:
        path = PEERS_DIR / f"{pair.name}_{peer}.npz"
        if not path.exists():
            continue
        with np.load(path) as d:
            if d["faces"].shape != s.F.shape or not np.array_equal(d["faces"], s.F):
                raise SystemExit(f"{path}: its source faces are not those of pair {pair.name}; rerun bench_peers.py")
            clock = {"seconds": float(d["seconds"]),
                     "cpu_seconds": float(d["cpu_seconds"]) if "cpu_seconds" in d else float("nan")}
            yield peer, np.asarray(d["positions"], dtype=np.float64), clock, {}


def measure(name, repeat):
    pair = pairs.load_pair(name)
    uv_t = solver.disk_conformal_map(pair.target.V, pair.target.F)
    rows = []
    for method, P, clock, extra in results(pair, repeat):
        e, q = pairs.score(pair, P), pairs.quality(pair, P, uv_t)
        if "surface_folds" in extra and extra["surface_folds"] != q["flipped"]:
            print(f"  note: {method} summary surface_folds {extra['surface_folds']} != measured {q['flipped']}")
        rows.append({"method": method, "mean": e["mean"], "median": e["median"], "p90": e["p90"],
                     "flipped": q["flipped"], "degenerate": q["degenerate"], "covered2": q["covered_twice"],
                     "landmark": q["landmark_error"], "off_surface": q["off_surface"],
                     "seconds": clock["seconds"], "cpu_seconds": clock["cpu_seconds"]})
    return pair, rows


def print_table(pair, rows):
    p = pairs.PAIRS[pair.name]
    kind = "held out" if p.held_out else "tuned"
    print(f"\n{pair.name} ({kind}): {p.source} -> {p.target}, {len(pair.source.F)} -> {len(pair.target.F)} faces, "
          f"{len(pair.scored_s)} scored points ({p.scored}); errors in outer-eye units")
    print(f"{'method':15s} {'mean':>7s} {'median':>7s} {'p90':>7s} {'flipped':>8s} {'degen':>6s} "
          f"{'cover2':>7s} {'landmark':>9s} {'seconds':>8s} {'cpu':>7s}")
    for r in rows:
        print(f"{r['method']:15s} {r['mean']:7.3f} {r['median']:7.3f} {r['p90']:7.3f} {r['flipped']:8d} "
              f"{r['degenerate']:6d} {100 * r['covered2']:6.2f}% {r['landmark']:9.1e} {r['seconds']:8.2f} "
              f"{r['cpu_seconds']:7.2f}")


def summary_tables(table):
    """The tables of benchmarks/README.md as Markdown lines: one row per method, one column
    per pair; ``mean (flipped / covered twice)``, then ``landmark error; degenerate``, then
    ``wall / CPU`` seconds."""
    names = list(table)
    methods = list(dict.fromkeys(r["method"] for t in table.values() for r in t["rows"]))
    cell = {(n, r["method"]): r for n in names for r in table[n]["rows"]}
    head = "| method | " + " | ".join(f"{n} ({'held out' if table[n]['held_out'] else 'tuned'})"
                                     for n in names) + " |"
    rule = "|---" * (len(names) + 1) + "|"

    def err(r):
        return f"{r['mean']:.3f} ({r['flipped']} / {100 * r['covered2']:.1f}%)"

    def marks(r):
        return f"{r['landmark']:.0e}; {r['degenerate']}"

    def sec(r):
        return f"{r['seconds']:.1f} / {r['cpu_seconds']:.1f}"

    lines = []
    for fmt in (err, marks, sec):
        lines += ["", head, rule]
        lines += ["| " + m + " | " + " | ".join(fmt(cell[n, m]) if (n, m) in cell else "" for n in names) + " |"
                  for m in methods]
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", nargs="+", default=list(pairs.PAIRS), choices=list(pairs.PAIRS))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    if not pairs.DATA.is_dir():
        raise SystemExit(f"shared data not found at {pairs.DATA}")
    table = {}
    for name in args.pairs:
        pair, rows = measure(name, args.repeat)
        print_table(pair, rows)
        table[name] = {"held_out": pairs.PAIRS[name].held_out, "rows": rows}
    out = pairs.REPO / "out" / "bench" / "fit.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(table, indent=1))
    tmp.replace(out)
    print("\n".join(summary_tables(table)))
    print(f"\n(cover2: share of the target's area covered twice or more; landmark: largest landmark error "
          f"over the target's diagonal; seconds, cpu: medians of wall clock and CPU time)  -> {out.relative_to(pairs.REPO)}")


if __name__ == "__main__":
    main()

"""The README's list of summary keys is the summary's: every key it writes is listed, and
every key listed is written (or is one of the nested ones the list explains)."""

import json
import re

from helpers import GOOD_LM, REPO, disk_mesh, write_obj

from solver import cli



def _listed():
    text = (REPO / "README.md").read_text()
    start = text.index("- `SUMMARY.json`, every key:")
    end = text.index("\n- ", start + 3)
    return set(re.findall(r"`([a-z_]+)`", text[start:end]))


def test_the_readme_lists_every_summary_key(tmp_path, capsys):
    V, F = disk_mesh(5, jitter=0.2, seed=1)
    src = write_obj(tmp_path / "s.obj", V, F)
    a = tmp_path / "A.json"
    a.write_text(json.dumps(GOOD_LM))
    assert cli.main(["register", str(src), str(src), "--source-landmarks", str(a), "--target-landmarks",
                     str(a), "--out", str(tmp_path / "R.npz"), "--summary", str(tmp_path / "S.json"),
                     "--quiet"]) == 0
    summary = json.loads((tmp_path / "S.json").read_text())
    listed = _listed()
    missing = sorted(set(summary) - listed)
    assert not missing, f"summary keys the README does not list: {missing}"
    nested = set(summary["seconds"]) | set(summary["unfold"]) | set(summary["moebius"])
    for side in (summary["source"], summary["target"]):  # what each mesh is and what was done
        nested |= set(side) | set(side["outer"])
        for piece in side["carried"]:
            nested |= set(piece)
    nested |= set(summary["focus"]) | {"focus_faces"}  # (only when computed on fewer faces)
    for level in summary.get("fit_levels", []):
        nested |= set(level)
    if "fit_kept" in summary:  # its counts name the start only when the fitted map folds
        nested |= set(summary["fit_kept"]) | set(summary["fit_kept"]["surface_folds"]) | {"start"}
    unknown = sorted(listed - set(summary) - nested)
    assert not unknown, f"keys the README lists that the summary does not have: {unknown}"

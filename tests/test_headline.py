"""The README's headline table is generated from the stored benchmark results
(`benchmarks/headline.py`, `docs/results/*.json`): it must be what they give, every number
must come from them (a changed result changes the table), and a missing result is one clear
error naming the file to produce."""
from __future__ import annotations

import json
import shutil

import pytest

from benchmarks import headline as H


def test_readme_table_is_what_the_results_give():
    # a stale README (a number edited by hand, or a result re-measured without --write) fails here
    assert H.main(["--check"]) == 0, "run `python benchmarks/headline.py --write`"


def test_every_row_reads_its_numbers_from_the_results(tmp_path):
    res = tmp_path / "results"
    shutil.copytree(H.RESULTS, res)
    before = H.table(res)
    # the real-footage network error and the association count, changed in the files, must change the table
    f = res / "real_footage.json"
    r = json.loads(f.read_text())
    real = r["data"]["rows"]["1 real 2D (BlazePose)"]["network"]
    old = real["mean_mpjpe_mm"]
    real["mean_mpjpe_mm"] = 1234.5
    f.write_text(json.dumps(r))
    g = res / "association_test.json"
    a = json.loads(g.read_text())
    a["data"]["goals"]["camera_free_right"]["value"] = 7
    g.write_text(json.dumps(a))
    after = H.table(res)
    assert f"{old:.1f} / " in before and "1234.5 / " in after and f"{old:.1f} / " not in after.split("\n")[2]
    assert "| 7 of 30" in after or " 7 of " in after
    assert len(after.split("\n")) == len(before.split("\n")) == 2 + len(H.ROWS)


def test_a_missing_result_names_the_file_to_produce(tmp_path):
    res = tmp_path / "results"
    shutil.copytree(H.RESULTS, res)
    (res / "occlusion_stress.json").unlink()
    with pytest.raises(SystemExit, match="occlusion_stress.json is missing"):
        H.table(res)


def test_every_result_records_its_command_commit_and_date():
    for f in sorted(H.RESULTS.glob("*.json")):
        p = json.loads(f.read_text())["produced_by"]
        assert p["command"].strip(), f
        assert len(p["commit"]) == 40 and all(c in "0123456789abcdef" for c in p["commit"]), f
        assert p["date"][:4] == "2026" and len(p["date"]) == 10, f


def test_add_stores_the_full_commit_of_an_abbreviation(tmp_path):
    """``--add --commit abc1234`` stores the 40-hex SHA (the check above needs it); a commit
    the repository does not have is one error naming it."""
    src = tmp_path / "r.json"
    src.write_text(json.dumps({"x": 1}))
    head = H.subprocess.run(["git", "-C", str(H.ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    out = H.add("probe", src, "python probe.py", None, results=tmp_path / "res", commit=head[:7])
    assert json.loads(out.read_text())["produced_by"]["commit"] == head
    with pytest.raises(SystemExit, match="not a commit"):
        H.add("probe", src, "python probe.py", None, results=tmp_path / "res", commit="0000000deadbeef")

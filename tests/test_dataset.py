"""synth.dataset: spec -> dataset, idempotent/resumable, local workers and a Dask LocalCluster
give byte-identical files to a serial run; eval.run scores a dataset per occlusion band."""
import json
import shutil
from pathlib import Path

import pytest
import torch

from synth.dataset import DATASET_FILE, SpecError, expand_jobs, generate, main, resolve_spec

SPEC = {"name": "t", "scenes": ["boxing", "crossing"], "seeds": [0], "cams": 4, "occlusion": ["low", "hard"],
        "engine": "labels", "frames": 40, "fps": 25}
NAMES = ["boxing_s0_c4_low", "boxing_s0_c4_hard", "crossing_s0_c4_low", "crossing_s0_c4_hard"]
BYTE_FILES = ("gt.npz", "cameras.npz")


def _meta_wo_command(p: Path) -> dict:
    m = json.loads(p.read_text())
    m.pop("command")
    return m


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    root = tmp_path_factory.mktemp("serial")
    ds = generate(resolve_spec(SPEC), root, workers=1, progress=False)
    return root, ds


def test_serial_dataset_json(serial):
    root, ds = serial
    assert ds["status"] == "complete" and ds["n_sequences"] == 4
    assert [s["name"] for s in ds["sequences"]] == NAMES
    on_disk = json.loads((root / DATASET_FILE).read_text())
    assert on_disk["status"] == "complete" and on_disk["spec"]["occlusion"] == ["low", "hard"]
    for s in ds["sequences"]:
        assert s["complete"] and s["landed"] and s["band"] == s["occlusion"], s
        assert s["command"].startswith("python -m synth.render --scene ") and f"--name {s['name']}" in s["command"]
    summ = ds["summary_by_occlusion"]
    assert summ["low"]["sequences"] == 2 and summ["hard"]["landed"] == 2
    assert summ["hard"]["mean_occluded_share"] > 0.30 > 0.20 > summ["low"]["mean_occluded_share"]
    assert ds["versions"]["numpy"] and ds["this_run"]["generated"] == 4


def test_one_sequence_regenerates_from_its_command(serial, tmp_path):
    """dataset.json's command for one sequence, rerun alone, reproduces its files byte for byte."""
    import shlex

    from synth.render import main as render
    root, ds = serial
    rec = ds["sequences"][1]
    argv = shlex.split(rec["command"])[3:]
    i = argv.index("--out")
    argv[i + 1] = str(tmp_path)
    assert render(argv) == 0
    for f in BYTE_FILES:
        assert (tmp_path / rec["name"] / f).read_bytes() == (root / rec["name"] / f).read_bytes()


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_workers_and_dask_local_cluster_identical_to_serial(serial, tmp_path):
    """--workers 2 (local processes) and a Dask LocalCluster with 2 single-threaded worker
    processes write the same gt.npz / cameras.npz bytes as the serial run."""
    root, _ = serial
    for how, kw in (("workers", {"workers": 2}), ("dask", {"workers": 2, "dask": "local"})):
        out = tmp_path / how
        ds = generate(resolve_spec(SPEC), out, progress=False, **kw)
        assert ds["status"] == "complete" and ds["this_run"]["generated"] == 4, how
        for name in NAMES:
            for f in BYTE_FILES:
                assert (out / name / f).read_bytes() == (root / name / f).read_bytes(), (how, name, f)
            assert _meta_wo_command(out / name / "meta.json") == _meta_wo_command(root / name / "meta.json")


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_rerun_is_idempotent_and_resumes(serial, tmp_path):
    root, _ = serial
    out = tmp_path / "ds"
    shutil.copytree(root, out)
    spec = resolve_spec(SPEC)
    # the copy's commands name the serial root; regenerate once so they name this root
    assert generate(spec, out, progress=False)["this_run"]["generated"] == 4
    stamp = {n: (out / n / "gt.npz").stat().st_mtime_ns for n in NAMES}
    again = generate(spec, out, progress=False)
    assert again["this_run"] == again["this_run"] | {"generated": 0, "skipped_complete": 4}
    assert {n: (out / n / "gt.npz").stat().st_mtime_ns for n in NAMES} == stamp
    # an interrupted run: one folder lost its meta.json, one temporary folder was left behind
    (out / NAMES[2] / "meta.json").unlink()
    (out / f".{NAMES[3]}.partial-abc123").mkdir()
    (out / f".{NAMES[3]}.partial-abc123" / "gt.npz").write_bytes(b"half")
    res = generate(spec, out, progress=False)
    assert res["this_run"]["generated"] == 1 and res["this_run"]["skipped_complete"] == 3
    assert (out / NAMES[2] / "meta.json").is_file() and not (out / f".{NAMES[3]}.partial-abc123").exists()
    assert (out / NAMES[2] / "gt.npz").read_bytes() == (root / NAMES[2] / "gt.npz").read_bytes()


def test_failed_job_leaves_status_incomplete(tmp_path, monkeypatch):
    import synth.dataset as D

    def broken(cfg, command):
        if cfg.name.endswith("hard"):
            raise RuntimeError("simulated crash")
        return real(cfg, command)
    real = D.run
    monkeypatch.setattr(D, "run", broken)
    ds = generate(resolve_spec(SPEC), tmp_path, workers=1, progress=False)
    assert ds["status"] == "incomplete" and len(ds["this_run"]["failed"]) == 2
    assert json.loads((tmp_path / DATASET_FILE).read_text())["status"] == "incomplete"
    assert not (tmp_path / NAMES[1] / "meta.json").exists()


@pytest.mark.parametrize("spec,message", [
    ({"scenes": ["boxing"]}, "needs 'scenes'"),
    ({"scenes": ["boxing"], "seeds": [0], "colour": 1}, "unknown key(s) colour"),
    ({"scenes": ["ballet"], "seeds": [0]}, "unknown scene(s)"),
    ({"scenes": ["boxing"], "seeds": [0, 0]}, "seeds lists a value twice"),
    ({"scenes": ["boxing"], "seeds": {"start": 0}}, "needs exactly 'start' and 'count'"),
    ({"scenes": ["boxing"], "seeds": [0], "occlusion": "extreme"}, "occlusion must be one of"),
    ({"scenes": ["boxing"], "seeds": [0], "engine": "eevee"}, "unknown engine(s)"),
    ({"scenes": ["boxing"], "seeds": [0], "cams": 40}, "cams must be in 1..16"),
    ({"scenes": ["boxing"], "seeds": [0], "frames": 1}, "frames must be an int >= 2"),
    ({"scenes": ["boxing"], "seeds": [0], "resolution": "big"}, "resolution must look like 640x480"),
])
def test_bad_spec_is_one_line(spec, message):
    with pytest.raises(SpecError, match=None) as e:
        resolve_spec(spec)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_cli_errors_and_dry_run(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenes: [boxing\n")
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "spec file not found" in capsys.readouterr().err
    good = tmp_path / "good.yaml"
    good.write_text("scenes: [dance]\nseeds: {start: 3, count: 2}\ncams: [2, 3]\nframes: 20\n")
    assert main([str(good), "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out.count("todo  python -m synth.render") == 4 and "4 sequences" in out
    assert not (tmp_path / "o").exists()
    jobs = expand_jobs(resolve_spec({"scenes": ["dance"], "seeds": [3], "engine": ["labels", "workbench"]}), "x")
    assert [j["name"] for j in jobs] == ["dance_s3_c4_labels", "dance_s3_c4_workbench"]


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_eval_reports_by_band(serial, tmp_path):
    """eval.run on a dataset root: report.json/md carry MPJPE per occlusion band for every
    method, and with exact 2D and exact cameras triangulation is exact in every band."""
    from eval.run import main as evaluate
    from flex.model import Flex, FlexConfig
    from flex.step import export_weights
    root, _ = serial
    w = tmp_path / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    out = tmp_path / "rep"
    assert evaluate([str(root), "--out", str(out), "--detector", "gt", "--association", "oracle", "--weights", str(w),
                     "--no-views-ablation"]) == 0
    rep = json.loads((out / "report.json").read_text())
    bb = rep["by_occlusion_band"]
    assert list(bb) == ["low", "hard"] and bb["low"]["sequences"] == bb["hard"]["sequences"] == 2
    assert bb["hard"]["mean_occluded_share"] > bb["low"]["mean_occluded_share"]
    for band in bb:
        assert set(bb[band]["mpjpe_mm"]) == set(rep["table1_mpjpe_mm"])
        assert bb[band]["mpjpe_mm"]["triangulation_exact"] < 1.0
    assert rep["config"]["dataset"]["status"] == "complete"
    md = (out / "report.md").read_text()
    assert "## MPJPE by occlusion band" in md and (out / "mpjpe_by_band.png").is_file()
    assert "## MPJPE by the number of cameras that see the joint" in md


@pytest.mark.blender
def test_rendered_jobs_in_worker_processes_after_bpy_import(tmp_path):
    """Regression: a parent that imported bpy has bpy's script folder on sys.path, which
    spawned workers inherit; they must still import the compiled bpy and render (this
    failed with "No module named '_bpy'" before run_job dropped those entries)."""
    pytest.importorskip("bpy")
    spec = resolve_spec({"scenes": ["boxing", "dance"], "seeds": [0], "cams": 1, "engine": "workbench",
                         "frames": 3, "resolution": "160x120"})
    ds = generate(spec, tmp_path, workers=2, progress=False)
    assert ds["status"] == "complete", ds["this_run"]["failed"]
    for name in ("boxing_s0_c1", "dance_s0_c1"):
        assert (tmp_path / name / "views" / "cam0.mp4").stat().st_size > 1000


def test_render_sequences_is_a_dataset(tmp_path, capsys):
    """synth.render --sequences 3 = a one-scene dataset: 3 consecutive seeds, dataset.json,
    the same gt bytes as the single-sequence command for that seed."""
    from synth.render import main as render
    assert render(["--scene", "dance", "--seed", "4", "--sequences", "3", "--frames", "30", "--labels-only",
                   "--occlusion", "hard", "--workers", "1", "--out", str(tmp_path / "many")]) == 0
    ds = json.loads((tmp_path / "many" / DATASET_FILE).read_text())
    assert ds["status"] == "complete" and [s["name"] for s in ds["sequences"]] == [
        "dance_s4_c4_hard", "dance_s5_c4_hard", "dance_s6_c4_hard"]
    assert render(["--scene", "dance", "--seed", "5", "--frames", "30", "--labels-only", "--occlusion", "hard",
                   "--out", str(tmp_path / "one")]) == 0
    assert ((tmp_path / "one" / "dance_s5_hard" / "gt.npz").read_bytes()
            == (tmp_path / "many" / "dance_s5_c4_hard" / "gt.npz").read_bytes())
    assert render(["--sequences", "2", "--name", "x", "--labels-only", "--out", str(tmp_path / "bad")]) == 2
    assert "--sequences cannot be combined with --name" in capsys.readouterr().err

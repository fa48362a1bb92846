"""`eval.run --workers/--dask/--fresh` (eval.batch): the same numbers whatever the engine, each
sequence's score in OUT/sequences/<name>.pkl, a rerun scoring only what is missing or stale.
Three tiny labels-only sequences (2 cameras x 20 frames), tiny untrained weights, the default
simulated detector (its random streams are what must not depend on the order)."""
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from eval import batch
from eval.run import main
from flex.model import Flex, FlexConfig
from flex.step import export_weights
from synth.render import main as render

REPO = Path(__file__).resolve().parents[1]
SEQS = ("boxing_s3", "crossing_s4", "dance_s5")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    base = tmp_path_factory.mktemp("batch")
    for seq in SEQS:
        scene, seed = seq.split("_s")
        assert render(["--scene", scene, "--seed", seed, "--cams", "2", "--frames", "20", "--labels-only",
                       "--out", str(base / "root")]) == 0
    w = base / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    return SimpleNamespace(base=base, root=base / "root", weights=w)


def _run(root, out, *extra):
    assert main([str(root.root), "--out", str(out), "--weights", str(root.weights), "--no-views-ablation", *extra]) == 0
    return json.loads((out / "report.json").read_text())


def _numbers(rep):
    return {k: v for k, v in rep.items() if k != "config"}


@pytest.mark.slow
def test_workers_and_dask_give_the_serial_numbers(root, tmp_path):
    """Every number of report.json (all but config) identical for --workers 1, --workers 2 and
    --dask local: each sequence is seeded by its name and scored on one torch thread."""
    serial = _run(root, tmp_path / "serial", "--workers", "1")
    two = _run(root, tmp_path / "two", "--workers", "2")
    dask = _run(root, tmp_path / "dask", "--dask", "local", "--workers", "2")
    assert list(serial["sequences"]) == list(SEQS)  # the sequences' order, not the completion order
    assert serial["config"]["run"]["scored"] == 3 and two["config"]["run"]["workers"] == 2
    assert _numbers(two) == _numbers(serial)
    assert _numbers(dask) == _numbers(serial)
    # the per-sequence files the tasks wrote are listed by every report's folder alike
    for out in ("serial", "two", "dask"):
        assert sorted(p.name for p in (tmp_path / out / "sequences").glob("*.pkl")) == [f"{s}.pkl" for s in SEQS]
        assert (tmp_path / out / SEQS[0] / "flex" / "subject0.npz").is_file()


@pytest.mark.slow
def test_a_rerun_scores_only_what_is_missing_or_stale(root, tmp_path, capsys):
    out = tmp_path / "rep"
    first = _run(root, out, "--workers", "1")
    assert (first["config"]["run"]["scored"], first["config"]["run"]["reused"]) == (3, 0)
    # one score lost (a killed run), one damaged (a truncated file): those two are scored again
    (out / "sequences" / f"{SEQS[0]}.pkl").unlink()
    damaged = out / "sequences" / f"{SEQS[1]}.pkl"
    damaged.write_bytes(damaged.read_bytes()[:100])
    capsys.readouterr()
    again = _run(root, out, "--workers", "1")
    assert (again["config"]["run"]["scored"], again["config"]["run"]["reused"]) == (2, 1)
    cap = capsys.readouterr()
    assert "reused 1 of 3 sequence score(s)" in cap.out + cap.err
    assert _numbers(again) == _numbers(first)
    # nothing changed: everything reused, the same report
    same = _run(root, out, "--workers", "1")
    assert (same["config"]["run"]["scored"], same["config"]["run"]["reused"]) == (0, 3)
    assert _numbers(same) == _numbers(first)
    # another setting (the detector's seed) makes every score stale; --fresh ignores fresh ones
    other = _run(root, out, "--workers", "1", "--seed", "1")
    assert other["config"]["run"]["scored"] == 3 and _numbers(other) != _numbers(first)
    fresh = _run(root, out, "--workers", "1", "--seed", "1", "--fresh")
    assert (fresh["config"]["run"]["scored"], fresh["config"]["run"]["reused"]) == (3, 0)
    assert _numbers(fresh) == _numbers(other)
    # a sequence whose data changed (its meta.json, which carries every file's checksum) is stale
    meta = root.root / SEQS[2] / "meta.json"
    text = meta.read_text()
    try:
        meta.write_text(text + "\n")
        edited = _run(root, out, "--workers", "1", "--seed", "1")
        assert (edited["config"]["run"]["scored"], edited["config"]["run"]["reused"]) == (1, 2)
    finally:
        meta.write_text(text)


def test_score_key_names_what_a_score_depends_on(root):
    from dataclasses import asdict

    from eval.pipeline import EvalConfig
    cfg = asdict(EvalConfig())
    k = batch.score_key(root.root / SEQS[0], cfg, "w" * 64, [])
    assert k["format"] == batch.RESULT_FORMAT and k["sequence"] == SEQS[0] and k["weights_sha256"] == "w" * 64
    assert len(k["meta_sha256"]) == 64 and "cache_dir" not in k["config"] and k["config"]["seed"] == 0
    assert batch.score_key(root.root / SEQS[0], cfg | {"seed": 1}, "w" * 64, []) != k
    assert batch.score_key(root.root / SEQS[1], cfg, "w" * 64, [])["meta_sha256"] != k["meta_sha256"]
    assert k["code_sha256"] == batch.code_sha256() and len(k["code_sha256"]) == 64


def test_the_code_fingerprint_follows_the_scoring_code(tmp_path):
    """A score computed by other code is not reused: the fingerprint changes with any source
    file of the scoring packages (a changed line, a new module) and not with the renderer's
    (synth/blender) or a non-Python file."""
    for rel in ("eval/a.py", "flex/b.py", "geometry/c.py", "synth/d.py", "synth/blender/e.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x = 1\n")
    fp = batch.code_sha256.__wrapped__
    before = fp(tmp_path)
    (tmp_path / "synth/blender/e.py").write_text("x = 2\n")
    (tmp_path / "eval/notes.txt").write_text("anything")
    assert fp(tmp_path) == before
    (tmp_path / "synth/d.py").write_text("x = 2\n")
    changed = fp(tmp_path)
    assert changed != before
    (tmp_path / "flex/new.py").write_text("")
    assert fp(tmp_path) != changed


@pytest.mark.parametrize("args, message", [
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--dask", "somewhere"], "--dask must be local or a scheduler address tcp://HOST:PORT, got 'somewhere'"),
])
def test_bad_parallel_options_are_one_line(root, tmp_path, args, message):
    p = subprocess.run([sys.executable, "-m", "eval.run", str(root.root), "--out", str(tmp_path / "r"), *args],
                       cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [f"error: {message}"]
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_line(root, tmp_path):
    p = subprocess.run([sys.executable, "-m", "eval.run", str(root.root), "--out", str(tmp_path / "r"), "--weights",
                        str(root.weights), "--dask", "tcp://127.0.0.1:9"], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    err = [ln for ln in p.stderr.strip().splitlines() if ln.startswith("error:")]
    assert p.returncode == 2 and len(err) == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err[0], p.stderr
    assert not (tmp_path / "r" / "report.json").exists()


def test_a_second_run_on_the_same_report_folder_is_refused(root, tmp_path, capsys):
    """OUT/.eval-run.lock: while another eval.run (a live pid on this host) holds the report
    folder, a second one is one line and exit 2; a lock left by a dead process is taken over."""
    import socket
    out = tmp_path / "rep"
    out.mkdir()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (out / batch.ReportLock.NAME).write_text(json.dumps({"pid": sleeper.pid, "host": socket.gethostname()}))
        capsys.readouterr()
        assert main([str(root.root), "--out", str(out), "--weights", str(root.weights), "--workers", "1"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: another eval.run run (pid {sleeper.pid}"), err
        assert not (out / "report.json").exists() and not (out / "sequences").exists()
    finally:
        sleeper.kill()
        sleeper.wait()
    rep = _run(root, out, "--workers", "1", "--no-true-identity")  # the holder is gone: its lock is stale
    assert rep["config"]["run"]["scored"] == 3 and not (out / batch.ReportLock.NAME).exists()

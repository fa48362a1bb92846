"""Bad files and damaged inputs: one clear line, the right exit code, nothing run or lost.

(Issue 15: unsafe and damaged weights files, damaged sequences in eval, overwrite
protection, datasets that verify what they resume, one run per root, bounds on typos.)"""
from __future__ import annotations

import pickle

import pytest
import torch

import flex
from flex.weights import WeightsError


class _Exploit:
    """Unpickling this runs ``open(target, "w")``: what a crafted .pt would do."""

    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (open, (self.target, "w"))


def test_crafted_weights_cannot_run_code(tmp_path):
    target = tmp_path / "pwned"
    bad = tmp_path / "evil.pt"
    torch.save({"config": {}, "state_dict": _Exploit(target)}, bad)
    with pytest.raises(WeightsError, match="asks to run code or build objects, refused"):
        flex.load(bad)
    assert not target.exists()
    # the same file as a plain pickle (not torch's zip format) is refused too
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps({"config": {}, "state_dict": _Exploit(target)}))
    with pytest.raises(WeightsError):
        flex.load(raw)
    assert not target.exists()


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_bytes(b""), "is empty"),
    (lambda p: p.write_bytes(b"not a torch file at all"), "is not a loadable FLEX file"),
    (lambda p: torch.save(torch.zeros(3), p), "holds a Tensor, expected a dict"),
    (lambda p: torch.save({"config": {}, "facts": {}}, p), "no state_dict or model entry"),
    (lambda p: torch.save({"config": {"width": 32, "heads": 4}, "state_dict": {"x": torch.zeros(1)}}, p), "does not fit this FLEX model"),
])
def test_damaged_weights_are_one_line(tmp_path, make, message):
    p = tmp_path / "w.pt"
    make(p)
    with pytest.raises(WeightsError, match=message) as e:
        flex.load(p)
    assert "\n" not in str(e.value) and str(p) in str(e.value)


def test_truncated_weights_and_eval_cli(tmp_path, capsys):
    """A download cut in half: one line from flex.load, exit 2 from eval.run (before any work)."""
    from eval.run import main
    good = tmp_path / "good.pt"
    torch.save({"format": "flexstudio-flex-v1", "config": {}, "state_dict": {}}, good)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(WeightsError, match="is not a loadable FLEX file"):
        flex.load(cut)
    seqs = tmp_path / "seqs"
    from synth.render import main as render
    assert render(["--scene", "boxing", "--cams", "2", "--frames", "20", "--labels-only", "--out", str(seqs)]) == 0
    capsys.readouterr()
    assert main([str(seqs), "--weights", str(cut), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "cut.pt" in err[0]
    assert not (tmp_path / "rep" / "report.json").exists()


def test_shipped_files_load_weights_only():
    """The bundled weights and the resumable training state are plain data (weights_only)."""
    from pathlib import Path

    from flex.weights import read
    assets = Path(flex.__file__).resolve().parents[1] / "assets"
    assert "state_dict" in read(assets / "flex_default.pt", "weights")
    assert read(assets / "flex_train_state.pt", "checkpoint")["step"] == 33000


# --- the evaluator isolates each sequence ----------------------------------------------------
@pytest.fixture(scope="module")
def good_seq(tmp_path_factory):
    from synth.render import main as render
    root = tmp_path_factory.mktemp("faults")
    assert render(["--scene", "boxing", "--cams", "2", "--frames", "20", "--labels-only", "--out", str(root)]) == 0
    return root / "boxing_s0"


def _damage(seq, how):
    import numpy as np
    if how == "truncated gt.npz":
        data = (seq / "gt.npz").read_bytes()
        (seq / "gt.npz").write_bytes(data[: len(data) // 3])
    elif how == "truncated cameras.npz":
        data = (seq / "cameras.npz").read_bytes()
        (seq / "cameras.npz").write_bytes(data[: len(data) // 3])
    elif how == "missing visibility":
        z = dict(np.load(seq / "gt.npz"))
        del z["visibility"]
        np.savez_compressed(seq / "gt.npz", **z)
    elif how == "wrong shape":
        z = dict(np.load(seq / "gt.npz"))
        z["joints2d"] = z["joints2d"][:, :, :, :10]
        np.savez_compressed(seq / "gt.npz", **z)
    elif how == "n_frames sixty":
        import json
        m = json.loads((seq / "meta.json").read_text())
        m["n_frames"] = "sixty"
        (seq / "meta.json").write_text(json.dumps(m))
    elif how == "NaN joints3d_world":
        z = dict(np.load(seq / "gt.npz"))
        z["joints3d_world"][0, 3, 5] = np.nan
        np.savez_compressed(seq / "gt.npz", **z)


DAMAGES = ["truncated gt.npz", "truncated cameras.npz", "missing visibility", "wrong shape", "n_frames sixty",
           "NaN joints3d_world"]


def test_one_damaged_sequence_is_skipped_with_its_reason(good_seq, tmp_path, capsys):
    """Each damage (all crashed the evaluation before, with a traceback and no report) is
    skipped with a one-line reason; the good sequence is scored, report.json is strict JSON
    and the exit code is 1 (some skipped)."""
    import json
    import shutil

    from eval.run import main
    mixed = tmp_path / "mixed"
    shutil.copytree(good_seq, mixed / "boxing_s0")
    for i, how in enumerate(DAMAGES):
        shutil.copytree(good_seq, mixed / f"damaged_{i}")
        _damage(mixed / f"damaged_{i}", how)
    out = tmp_path / "rep"
    capsys.readouterr()
    assert main([str(mixed), "--out", str(out), "--detector", "gt", "--no-views-ablation"]) == 1
    text = (out / "report.json").read_text()

    def refuse(c):
        raise AssertionError(f"bare {c} in report.json")
    rep = json.loads(text, parse_constant=refuse)
    assert list(rep["sequences"]) == ["boxing_s0"]
    skipped = rep["config"]["skipped"]
    assert len(skipped) == len(DAMAGES)
    assert all(why and "\n" not in why for why in skipped.values())
    assert "visibility" in skipped[str(mixed / "damaged_2")] and "sixty" in skipped[str(mixed / "damaged_4")]
    assert "NaN" in skipped[str(mixed / "damaged_5")]


def test_a_failure_while_evaluating_skips_that_sequence_only(good_seq, tmp_path, monkeypatch, capsys):
    import shutil

    import eval.pipeline as P
    from eval.run import main
    root = tmp_path / "two"
    shutil.copytree(good_seq, root / "boxing_s0")
    shutil.copytree(good_seq, root / "boxing_s9")
    real = P.evaluate_sequence

    def flaky(d, model, cfg):
        if d.path.name == "boxing_s9":
            raise FloatingPointError("reconstruction diverged")
        return real(d, model, cfg)
    monkeypatch.setattr(P, "evaluate_sequence", flaky)
    # --workers 1: the patched pipeline runs in this process (spawned workers would not see it)
    assert main([str(root), "--out", str(tmp_path / "rep"), "--detector", "gt", "--no-views-ablation", "--workers", "1"]) == 1
    cap = capsys.readouterr()
    assert "skipped boxing_s9 (gt): FloatingPointError: reconstruction diverged" in cap.out + cap.err
    assert "1 sequence(s) skipped" in cap.err
    assert (tmp_path / "rep" / "report.json").is_file()


def test_out_is_checked_before_any_work(good_seq, tmp_path, capsys, monkeypatch):
    import eval.pipeline as P
    from eval.run import main
    a_file = tmp_path / "taken"
    a_file.write_text("not a folder")

    def never(*a, **k):
        raise AssertionError("evaluated although --out is unusable")
    monkeypatch.setattr(P, "evaluate_sequence", never)
    capsys.readouterr()
    assert main([str(good_seq), "--out", str(a_file), "--detector", "gt"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write to output folder" in err[0]
    assert a_file.read_text() == "not a folder"


# --- synth.render never replaces a folder silently ---------------------------------------------
def _render(out, *extra):
    from synth.render import main as render
    return render(["--scene", "dance", "--cams", "2", "--frames", "12", "--labels-only", "--out", str(out), *extra])


def test_existing_sequence_needs_overwrite(tmp_path, capsys):
    assert _render(tmp_path) == 0
    seq = tmp_path / "dance_s0"
    before = (seq / "gt.npz").read_bytes()
    (seq / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert _render(tmp_path) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already holds a sequence; pass --overwrite" in err[0]
    assert (seq / "notes.txt").read_text() == "mine" and (seq / "gt.npz").read_bytes() == before
    assert _render(tmp_path, "--overwrite") == 0
    assert not (seq / "notes.txt").exists() and (seq / "meta.json").is_file()


def test_labels_only_never_deletes_rendered_views(tmp_path, capsys):
    assert _render(tmp_path) == 0
    views = tmp_path / "dance_s0" / "views"
    views.mkdir()
    (views / "cam0.mp4").write_bytes(b"rendered video")
    capsys.readouterr()
    assert _render(tmp_path, "--overwrite") == 2
    assert "has rendered views that a --labels-only run would delete" in capsys.readouterr().err
    assert (views / "cam0.mp4").read_bytes() == b"rendered video"


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_a_folder_that_is_not_ours_is_never_touched(tmp_path, capsys, kind):
    target = tmp_path / "dance_s0"
    if kind == "folder":
        target.mkdir()
        (target / "thesis.tex").write_text("years of work")
    else:
        target.write_text("a file named like the sequence")
    capsys.readouterr()
    assert _render(tmp_path, "--overwrite") == 2
    assert "is not a sequence folder of ours" in capsys.readouterr().err
    if kind == "folder":
        assert (target / "thesis.tex").read_text() == "years of work"
    else:
        assert target.read_text() == "a file named like the sequence"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial folder left behind


@pytest.mark.parametrize("argv, message", [
    (["--frames", "100000000"], "--frames must be in 2..100000"),
    (["--out", ""], "--out is empty"),
    (["--seed", "-1"], "--seed must be in 0..2147483647"),
])
def test_typos_that_would_cost_hours_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    from synth.render import main as render
    monkeypatch.chdir(tmp_path)  # --out "" must not write into the working directory
    capsys.readouterr()
    assert render(["--labels-only", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not any(tmp_path.iterdir())


def test_eval_out_empty_is_one_line(good_seq, tmp_path, capsys, monkeypatch):
    from eval.run import main
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main([str(good_seq), "--out", ""]) == 2
    assert "--out is empty" in capsys.readouterr().err and not any(tmp_path.iterdir())


@pytest.mark.parametrize("make, extra, message", [
    (lambda p: p.write_bytes(bytes(range(128, 256)) * 3), [], "is not a text file"),
    (lambda p: p.write_text("name: x\nscenes: [boxing]\nseeds: [0]\n"), ["--dask", "foo"], "--dask must be local or a scheduler address"),
])
def test_dataset_one_liners(tmp_path, capsys, make, extra, message):
    from synth.dataset import main
    spec = tmp_path / "spec.yaml"
    make(spec)
    capsys.readouterr()
    assert main([str(spec), "--out", str(tmp_path / "ds"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "ds").exists()


# --------------------------------------------------------------------------------------
# Datasets: verified resume, one run per root, workers that die with their parent
# --------------------------------------------------------------------------------------
DS_SPEC = {"name": "f", "scenes": ["boxing", "crossing"], "seeds": [0], "cams": 2, "engine": "labels", "frames": 12}


@pytest.fixture()
def small_dataset(tmp_path):
    from synth.dataset import generate, resolve_spec
    spec = resolve_spec(DS_SPEC)
    ds = generate(spec, tmp_path / "ds", workers=1, progress=False)
    assert ds["status"] == "complete"
    return spec, tmp_path / "ds"


def test_meta_records_every_file_and_verify_finds_damage(small_dataset):
    """meta.json lists size and sha256 of every other file (gt.npz, cameras.npz and the
    two COCO files of a 2-camera labels-only sequence); verify_sequence passes it, and
    names a truncated gt.npz and a deleted cameras.npz."""
    import json as _json

    from synth.io import verify_sequence
    _, root = small_dataset
    seq = root / "boxing_s0_c2"
    files = _json.loads((seq / "meta.json").read_text())["files"]
    assert sorted(files) == ["calibration.toml", "cameras.npz", "coco/cam0.json", "coco/cam1.json", "gt.npz"]
    assert files["gt.npz"]["bytes"] == (seq / "gt.npz").stat().st_size and len(files["gt.npz"]["sha256"]) == 64
    assert verify_sequence(seq) is None
    data = (seq / "gt.npz").read_bytes()
    (seq / "gt.npz").write_bytes(data[: len(data) // 2])
    assert "gt.npz has" in verify_sequence(seq) and "meta.json says" in verify_sequence(seq)
    (seq / "gt.npz").write_bytes(data[:-1] + bytes([data[-1] ^ 1]))   # same size, one bit off
    assert verify_sequence(seq) == "gt.npz does not match its checksum in meta.json"
    (seq / "gt.npz").write_bytes(data)
    (seq / "cameras.npz").unlink()
    assert verify_sequence(seq) == "cameras.npz is missing"


def test_rerun_redoes_a_damaged_sequence(small_dataset):
    """A truncated gt.npz in one sequence and a deleted cameras.npz in the other: the rerun
    says so, regenerates exactly those two (byte-identical to before) and ends complete;
    --dry-run lists them as 'redo' first."""
    from synth.dataset import generate
    spec, root = small_dataset
    before = {n: (root / n / "gt.npz").read_bytes() for n in ("boxing_s0_c2", "crossing_s0_c2")}
    g = root / "boxing_s0_c2" / "gt.npz"
    g.write_bytes(g.read_bytes()[:100])
    (root / "crossing_s0_c2" / "cameras.npz").unlink()
    ds = generate(spec, root, workers=1, progress=False)
    assert ds["status"] == "complete" and ds["this_run"]["generated"] == 2
    assert set(ds["this_run"]["redone_damaged"]) == {"boxing_s0_c2", "crossing_s0_c2"}
    assert "cameras.npz is missing" in ds["this_run"]["redone_damaged"]["crossing_s0_c2"]
    assert {n: (root / n / "gt.npz").read_bytes() for n in before} == before
    again = generate(spec, root, workers=1, progress=False)
    assert again["this_run"]["generated"] == 0 and again["this_run"]["redone_damaged"] == {}


def test_second_run_on_a_root_is_refused(small_dataset, tmp_path, capsys):
    """While a live process holds the root's lock a second run is one line, exit 2, and
    touches nothing; a lock left by a dead process is taken over."""
    import json as _json
    import socket
    import subprocess
    import sys

    from synth.dataset import DatasetLock, SpecError, generate, main
    spec, root = small_dataset
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (root / DatasetLock.NAME).write_text(_json.dumps({"pid": sleeper.pid, "host": socket.gethostname()}))
        spec_file = tmp_path / "s.yaml"
        spec_file.write_text("name: f\nscenes: [boxing, crossing]\nseeds: [0]\ncams: 2\nengine: labels\nframes: 12\n")
        before = (root / "dataset.json").read_bytes()
        assert main([str(spec_file), "--out", str(root), "--workers", "1"]) == 2
        err = capsys.readouterr().err
        assert f"another synth.dataset run (pid {sleeper.pid}" in err and err.count("\n") == 1
        assert (root / "dataset.json").read_bytes() == before
        with pytest.raises(SpecError, match="another synth.dataset run"):
            generate(spec, root, workers=1, progress=False)
    finally:
        sleeper.kill()
        sleeper.wait()
    # the holder is dead now: its lock is stale and is taken over; the run removes it after
    assert generate(spec, root, workers=1, progress=False)["status"] == "complete"
    assert not (root / DatasetLock.NAME).exists()


def test_workers_exit_when_the_main_process_is_killed(tmp_path):
    """synth.dataset with 2 local workers on a 6-sequence spec, SIGKILLed while its workers
    run: within 5 s no worker process is left (they watch their parent)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    spec_file = tmp_path / "s.yaml"
    spec_file.write_text("name: k\nscenes: [boxing, crossing, dance]\nseeds: [0, 1]\ncams: 4\nengine: labels\n"
                         "frames: 400\nocclusion: [hard]\n")
    main_p = subprocess.Popen([sys.executable, "-m", "synth.dataset", str(spec_file), "--out", str(tmp_path / "ds"),
                               "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children(pid):
        out = []
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                            out.append(int(d))
                except (OSError, ValueError, IndexError):
                    pass
        return out

    kids = []
    for _ in range(200):                    # wait (up to 40 s) for the pool's workers to start
        time.sleep(0.2)
        kids = children(main_p.pid)
        if len(kids) >= 2 or main_p.poll() is not None:
            break
    assert main_p.poll() is None and len(kids) >= 2, "the workers did not start"
    main_p.send_signal(signal.SIGKILL)
    main_p.wait()
    deadline = time.time() + 5
    alive = kids
    while time.time() < deadline and alive:
        time.sleep(0.2)
        alive = [k for k in kids if os.path.exists(f"/proc/{k}") and open(f"/proc/{k}/stat").read().split()[2] != "Z"]
    assert not alive, f"workers {alive} outlived their killed parent"


def test_spec_size_bound_and_dask_failure(tmp_path, capsys):
    """A spec of 2 x 20,000 sequences is one line naming its axes unless --yes (dry run
    then lists them); an unreachable Dask scheduler leaves dataset.json 'failed' with the
    error, not 'running'."""
    import json as _json

    from synth.dataset import main
    big = tmp_path / "big.yaml"
    big.write_text("name: b\nscenes: [boxing, dance]\nseeds: {start: 0, count: 20000}\nengine: labels\n")
    assert main([str(big), "--out", str(tmp_path / "b"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "asks for 40,000 sequences (more than 10,000; 2 scenes x 20000 seeds x 1 cams" in err and "--yes" in err
    small = tmp_path / "s.yaml"
    small.write_text("name: s\nscenes: [boxing]\nseeds: [0]\nengine: labels\nframes: 10\n")
    assert main([str(small), "--out", str(tmp_path / "d"), "--dask", "tcp://127.0.0.1:1"]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    ds = _json.loads((tmp_path / "d" / "dataset.json").read_text())
    assert ds["status"] == "failed" and "cannot reach the Dask scheduler" in ds["error"]


def test_coco_file_name_names_what_exists(small_dataset, tmp_path):
    """Labels only: file_name and video are null (there is no image); a folder with the
    camera's video: the .mp4 (frame in frame_index); with PNG frames: the PNG."""
    import json as _json

    from synth.coco import write_coco
    from synth.io import read_sequence
    from synth.motion.library import make_scene
    from synth.sequence import build_sequence
    _, root = small_dataset
    im = _json.loads((root / "boxing_s0_c2" / "coco" / "cam0.json").read_text())["images"]
    assert im[3]["file_name"] is None and im[3]["video"] is None and im[3]["frame_index"] == 3
    seq = build_sequence(make_scene("boxing", 0, 12, 25.0, body="capsule"), 2)
    folder = tmp_path / "f"
    (folder / "views" / "cam1").mkdir(parents=True)
    (folder / "views" / "cam0.mp4").write_bytes(b"")
    (folder / "views" / "cam1" / "000000.png").write_bytes(b"")
    write_coco(seq, folder)
    c0 = _json.loads((folder / "coco" / "cam0.json").read_text())["images"][5]
    c1 = _json.loads((folder / "coco" / "cam1.json").read_text())["images"][5]
    assert (c0["file_name"], c0["frame_index"]) == ("views/cam0.mp4", 5)
    assert c1["file_name"] == "views/cam1/000005.png"
    assert read_sequence(root / "boxing_s0_c2").meta["n_frames"] == 12


def test_preview_frames_are_bounded(small_dataset, capsys):
    """preview --frames 5000 is one line (1..24 accepted); --frames 24 on a 12-frame
    sequence draws 12 columns, not 24 (no frame twice)."""
    from synth.preview import contact_sheet, main
    _, root = small_dataset
    assert main([str(root / "boxing_s0_c2"), "--frames", "5000"]) == 2
    assert "--frames must be in 1..24" in capsys.readouterr().err
    import matplotlib.image as mpimg
    wide = mpimg.imread(contact_sheet(root / "boxing_s0_c2", 24))
    assert wide.shape[1] < 2.6 * 13 * 120   # 12 columns of 2.6 in at 120 dpi (about 3,744 px), not 24


def test_degenerate_2d_is_not_a_pose():
    """flex API: a view whose joints all sit on one pixel is missing (view_mask False
    there), and the output for the other view is the same as with that view absent
    (to 1e-5 m); one view all-NaN: view_mask says it had no 2D; nothing usable at all (all
    views on one point) is one ValueError line."""
    import numpy as np

    from synth.motion.library import make_scene
    from synth.sequence import build_sequence
    seq = build_sequence(make_scene("boxing", 20_001, 30, 25.0, body="capsule"), 2)
    kp = np.concatenate([seq.joints2d[0], np.ones(seq.joints2d[0].shape[:-1] + (1,))], axis=-1)  # (2, 30, 17, 3)
    model = flex.load()
    alone = model.reconstruct(kp[:1])
    point = kp.copy()
    point[1, ..., :2] = [320.0, 240.0]
    out = model.reconstruct(point)
    assert not out.view_mask[1].any() and out.view_mask[0].all()
    nan = kp.copy()
    nan[1] = np.nan
    out_nan = model.reconstruct(nan)
    assert not out_nan.view_mask[1].any()
    np.testing.assert_allclose(out.joints3d[0], out_nan.joints3d[0], atol=1e-5)
    assert np.abs(out_nan.joints3d[0] - alone.joints3d[0]).max() < 1e-4
    both = kp.copy()
    both[..., :2] = [320.0, 240.0]
    with pytest.raises(ValueError, match="no view-frame with >= 4 usable joints spread over more than 2 px"):
        model.reconstruct(both)


def test_overlay_never_leaves_a_partial_folder(small_dataset, capsys):
    """synth.overlay on a sequence whose cam1 video is 4 frames short: one line, exit 2,
    and neither overlay/ nor a temporary folder is left (before: a partial
    overlay/cam1.mp4); with whole videos overlay/ gets both videos and check.png."""
    import cv2
    import numpy as np

    from synth.overlay import main
    _, root = small_dataset
    seq = root / "crossing_s0_c2"
    (seq / "views").mkdir()
    for c, n in ((0, 12), (1, 8)):
        wr = cv2.VideoWriter(str(seq / "views" / f"cam{c}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (640, 480))
        for _ in range(n):
            wr.write(np.full((480, 640, 3), 90, np.uint8))
        wr.release()
    assert main([str(seq)]) == 2
    err = capsys.readouterr().err
    assert "cam1.mp4 has fewer frames (8) than the labels (12)" in err and err.count("\n") == 1
    assert not (seq / "overlay").exists() and not list(seq.glob(".overlay.partial-*"))
    wr = cv2.VideoWriter(str(seq / "views" / "cam1.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (640, 480))
    for _ in range(12):
        wr.write(np.full((480, 640, 3), 90, np.uint8))
    wr.release()
    assert main([str(seq)]) == 0
    assert sorted(p.name for p in (seq / "overlay").iterdir()) == ["cam0.mp4", "cam1.mp4", "check.png"]


def test_replace_folder_moves_the_old_one_aside_and_puts_it_back_on_failure(tmp_path, monkeypatch):
    """geometry.files.replace_folder: the new folder takes the old one's place; if the swap
    fails the old folder is where it was, whole, and nothing hidden is left beside it."""
    import os
    from pathlib import Path

    from geometry.files import replace_folder
    final, new = tmp_path / "seq", tmp_path / ".seq.partial-1"
    final.mkdir()
    (final / "a.txt").write_text("old")
    new.mkdir()
    (new / "a.txt").write_text("new")
    replace_folder(new, final)
    assert (final / "a.txt").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["seq"]
    new.mkdir()
    (new / "a.txt").write_text("newer")
    real = os.replace

    def fail_second(src, dst):
        if Path(src) == new:
            raise OSError("disk full")
        return real(src, dst)
    monkeypatch.setattr(os, "replace", fail_second)
    with pytest.raises(OSError, match="disk full"):
        replace_folder(new, final)
    assert (final / "a.txt").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".seq.partial-1", "seq"]  # the caller removes its tmp

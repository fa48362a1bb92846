"""Bad files and damaged inputs: one clear line, the right exit code, nothing run or lost.

(Issue 15, first part: unsafe and damaged weights files.)"""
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
    assert main([str(root), "--out", str(tmp_path / "rep"), "--detector", "gt", "--no-views-ablation"]) == 1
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

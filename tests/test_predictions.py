"""`python -m eval.run ROOT --predictions DIR`: a user's own method scored from files
(eval.predictions), on a tiny labels-only sequence (2 cameras x 20 frames) and a copy of it."""
import contextlib
import io
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from eval import predictions as PR
from eval.run import main
from flex.model import Flex, FlexConfig
from flex.step import export_weights
from synth.io import read_sequence
from synth.render import main as render

OFFSET_M = 0.020  # every non-root joint moved +20 mm along world x
#: the tests of the one real evaluation they share (~15 s on the 2-core machine, FLEX + fit
#: on 2 x 2 views x 20 frames); the bad-input and unit tests below take milliseconds
shared_run = pytest.mark.slow


def _write(folder: Path, seq: str, **arrays) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / f"{seq}.npz", **arrays)
    return folder / f"{seq}.npz"


def _to_cam(X_world, R, t):
    """(S, T, 17, 3) world -> (S, C, T, 17, 3) in each camera's frame, X_cam = R X_world + t."""
    return np.einsum("ctij,stnj->sctni", R, X_world) + t[None, :, :, None, :]


def _listing(*folders) -> dict:
    """Every file and folder below ``folders``: {path: (size, mtime_ns)}."""
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for f in folders for p in sorted(Path(f).rglob("*"))}


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """ROOT with two sequences (boxing_s0 and a copy, boxing_s9), tiny untrained weights,
    and the ground truth of boxing_s0."""
    base = tmp_path_factory.mktemp("pred")
    root = base / "root"
    assert render(["--scene", "boxing", "--cams", "2", "--frames", "20", "--labels-only", "--out", str(root)]) == 0
    shutil.copytree(root / "boxing_s0", root / "boxing_s9")
    w = base / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    return SimpleNamespace(base=base, root=root, weights=w, data=read_sequence(root / "boxing_s0"))


@pytest.fixture(scope="module")
def scored(studio):
    """One real evaluation (exact 2D, oracle association) with five predictions folders:
    the truth, the truth with a known offset (world and camera form), the truth in reversed
    subject order with identities 'unknown', and a folder covering boxing_s0 only."""
    d = studio.data
    X = d.gt["joints3d_world"]  # (S, T, 17, 3)
    R, t = d.cameras["R"], d.cameras["t"]
    shifted = X.copy()
    shifted[:, :, 1:, 0] += OFFSET_M
    dirs = {k: studio.base / "preds" / k for k in ("exact", "offset_world", "offset_cam", "reversed", "partial")}
    for seq in ("boxing_s0", "boxing_s9"):
        _write(dirs["exact"], seq, joints3d_world=X)
        _write(dirs["offset_world"], seq, joints3d_world=shifted, name="offset")
        _write(dirs["offset_cam"], seq, joints3d_cam=_to_cam(shifted, R, t), name="offset (camera frames)")
        _write(dirs["reversed"], seq, joints3d_world=X[::-1].copy(), identities="unknown")
    _write(dirs["partial"], "boxing_s0", joints3d_world=X, valid=np.ones(X.shape[:2], bool))
    before = _listing(studio.root, studio.base / "preds")
    out = studio.base / "report"
    err = io.StringIO()
    args = [str(studio.root), "--out", str(out), "--detector", "gt", "--association", "oracle", "--weights",
            str(studio.weights), "--no-views-ablation"]
    for k in dirs:
        args += ["--predictions", str(dirs[k])]
    with contextlib.redirect_stderr(err):
        rc = main(args)
    return SimpleNamespace(rc=rc, out=out, rep=json.loads((out / "report.json").read_text()),
                           md=(out / "report.md").read_text(), err=err.getvalue(), before=before,
                           after=_listing(studio.root, studio.base / "preds"), dirs=dirs)


@shared_run
def test_ground_truth_as_predictions_scores_zero(scored):
    assert scored.rc == 0
    s = scored.rep["summary"]["methods"]["pred:exact"]
    assert s["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6) and s["mpjpe_metric_mm"] == pytest.approx(0.0, abs=1e-6)
    assert s["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-6) and s["coverage"] == 1.0
    assert scored.rep["table1_mpjpe_mm"]["pred:exact"]["mean"] == pytest.approx(0.0, abs=1e-6)
    for seq in ("boxing_s0", "boxing_s9"):
        m = scored.rep["sequences"][seq]["methods"]["pred:exact"]
        assert m["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6) and len(m["per_subject"]) == 2
        p = scored.rep["sequences"][seq]["predictions"]["pred:exact"]
        assert p == {"identities": "ground_truth", "matching": [0, 1], "matching_is_given_order": True,
                     "file": str(scored.dirs["exact"] / f"{seq}.npz"), "n_predicted_subjects": 2,
                     "gt_subjects_not_scored": []}
    # beside the built-in methods, in every breakdown, with the folder's name as its label
    rep = scored.rep
    assert list(rep["summary"]["method_labels"])[:2] == ["flex", "flex_fit"]
    assert rep["summary"]["method_labels"]["pred:exact"] == "exact"
    assert rep["per_joint_mpjpe_mm"]["pred:exact"]["r_wrist"] == pytest.approx(0.0, abs=1e-6)
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in rep["mpjpe_by_views_visible_mm"]["pred:exact"].values()
               if v is not None)
    assert all(b["mpjpe_mm"]["pred:exact"] == pytest.approx(0.0, abs=1e-6) for b in rep["by_occlusion_band"].values())
    assert "| exact | 0.0 |" in scored.md and "| offset (camera frames) |" in scored.md
    z = np.load(scored.out / "boxing_s0" / "pred-exact" / "subject1.npz")
    assert z["joints3d_subj"].shape == (2, 20, 17, 3) and np.isfinite(z["joints3d_subj"]).all()


@shared_run
def test_known_offset_gives_known_metric_mpjpe(scored):
    """+20 mm on the 16 non-root joints, root unchanged: the root-relative error is 20 mm on
    16 of 17 joints in every view-frame, so metric MPJPE = 20 * 16 / 17 mm."""
    want = 20.0 * 16 / 17
    assert scored.rep["summary"]["methods"]["pred:offset"]["mpjpe_metric_mm"] == pytest.approx(want, abs=0.01)
    for seq in ("boxing_s0", "boxing_s9"):
        for subj in scored.rep["sequences"][seq]["methods"]["pred:offset"]["per_subject"]:
            assert subj["mpjpe_metric_mm"] == pytest.approx(want, abs=0.01) and subj["coverage"] == 1.0


@shared_run
def test_camera_frame_form_scores_as_the_world_form(scored):
    world = scored.rep["summary"]["methods"]["pred:offset"]
    cam = scored.rep["summary"]["methods"]["pred:offset (camera frames)"]
    assert set(world) == set(cam) and len(world) > 5
    for k in world:
        assert cam[k] == pytest.approx(world[k], rel=1e-9, abs=1e-9), k


@shared_run
def test_unknown_identities_are_matched_back(scored):
    s = scored.rep["summary"]["methods"]["pred:reversed"]
    assert s["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6) and s["coverage"] == 1.0
    p = scored.rep["sequences"]["boxing_s0"]["predictions"]["pred:reversed"]
    assert p["identities"] == "unknown" and p["matching"] == [1, 0] and p["matching_is_given_order"] is False
    assert p["matching_mpjpe_mm"] == [0.0, 0.0] and p["unmatched_predicted_subjects"] == []
    assert "boxing_s0: [1, 0] (reordered)" in scored.md


@shared_run
def test_partial_folder_scores_what_it_has_and_lists_the_rest(scored):
    rep = scored.rep
    p = rep["predictions"]["pred:partial"]
    assert p["sequences_scored"] == ["boxing_s0"] and p["missing_sequences"] == ["boxing_s9"]
    assert rep["sequences"]["boxing_s9"]["predictions"]["pred:partial"] == {"file": None, "missing": True}
    assert rep["sequences"]["boxing_s9"]["methods"]["pred:partial"]["coverage"] == 0.0
    assert rep["sequences"]["boxing_s0"]["methods"]["pred:partial"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    warn = [ln for ln in scored.err.splitlines() if ln.startswith("warning: predictions")]
    assert len(warn) == 1 and "partial" in warn[0] and "1 of 2" in warn[0] and "boxing_s9" in warn[0]
    assert "| partial |" in scored.md and "| 1 | boxing_s9 |" in scored.md
    assert rep["config"]["predictions"] == [str(v) for v in scored.dirs.values()]


@shared_run
def test_root_and_predictions_are_never_written(scored):
    assert scored.after == scored.before and len(scored.before) > 10


def _bad(studio):
    X = studio.data.gt["joints3d_world"]
    R, t = studio.data.cameras["R"], studio.data.cameras["t"]
    nan = np.full_like(X, np.nan)
    return {
        "wrong ndim": ({"joints3d_world": X[..., 0, :]}, "boxing_s0", "has shape (2, 20, 3); expected (S, T, 17, 3)"),
        "wrong joint count": ({"joints3d_world": X[:, :, :15]}, "boxing_s0", "has 15 joints; expected the 17"),
        "NaN only": ({"joints3d_world": nan}, "boxing_s0", "nothing predicted"),
        "valid all False": ({"joints3d_world": X, "valid": np.zeros(X.shape[:2], bool)}, "boxing_s0",
                            "nothing predicted"),
        "wrong frame count": ({"joints3d_world": X[:, :19]}, "boxing_s0", "has 19 frames, sequence boxing_s0 has 20"),
        "too many subjects": ({"joints3d_world": np.concatenate([X, X[:1]])}, "boxing_s0",
                              "has 3 subjects, sequence boxing_s0 has 2"),
        "wrong camera count": ({"joints3d_cam": _to_cam(X, R, t)[:, :1]}, "boxing_s0", "has 1 cameras"),
        "both forms": ({"joints3d_world": X, "joints3d_cam": _to_cam(X, R, t)}, "boxing_s0",
                       "both joints3d_world and joints3d_cam"),
        "neither form": ({"joints": X}, "boxing_s0", "unknown key(s) joints"),
        "bad valid": ({"joints3d_world": X, "valid": np.ones((2, 3), bool)}, "boxing_s0", "valid has shape (2, 3)"),
        "bad identities": ({"joints3d_world": X, "identities": "guess"}, "boxing_s0", "identities is 'guess'"),
        "unknown sequence": ({"joints3d_world": X}, "walking_s3", "unknown sequence 'walking_s3'"),
        "corrupt file": (b"\x00garbage, not an npz" * 10, "boxing_s0", "not a readable .npz archive"),
        "truncated npz": ("truncate", "boxing_s0", "not a readable .npz archive"),
    }


BAD_CASES = ("wrong ndim", "wrong joint count", "NaN only", "valid all False", "wrong frame count",
             "too many subjects", "wrong camera count", "both forms", "neither form", "bad valid", "bad identities",
             "unknown sequence", "corrupt file", "truncated npz")


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_predictions_are_one_line_before_any_evaluation(studio, case, tmp_path, monkeypatch, capsys):
    import eval.pipeline as P
    content, seq, message = _bad(studio)[case]
    folder = tmp_path / "mine"
    _write(folder, "boxing_s9", joints3d_world=studio.data.gt["joints3d_world"])  # a good file beside the bad one
    f = folder / f"{seq}.npz"
    if isinstance(content, dict):
        _write(folder, seq, **content)
    elif content == "truncate":
        _write(folder, seq, joints3d_world=studio.data.gt["joints3d_world"])
        f.write_bytes(f.read_bytes()[:-200])
    else:
        f.write_bytes(content)

    def never(*a, **k):
        raise AssertionError("evaluated although a predictions file is bad")
    monkeypatch.setattr(P, "evaluate_sequence", never)
    before = _listing(studio.root, folder)
    capsys.readouterr()
    assert main([str(studio.root), "--out", str(tmp_path / "rep"), "--detector", "gt", "--weights",
                 str(studio.weights), "--no-views-ablation", "--predictions", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: predictions {f}: ") and message in err[0], err
    assert _listing(studio.root, folder) == before


def test_two_folders_with_one_name_and_out_inside_a_folder_are_refused(studio, tmp_path, capsys):
    X = studio.data.gt["joints3d_world"]
    a = _write(tmp_path / "a", "boxing_s0", joints3d_world=X, name="mine").parent
    b = _write(tmp_path / "b", "boxing_s0", joints3d_world=X, name="mine").parent
    assert main([str(studio.root), "--out", str(tmp_path / "rep"), "--predictions", str(a), "--predictions", str(b)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "method name 'mine' is also" in err[0]
    assert main([str(studio.root), "--out", str(a / "rep"), "--predictions", str(a)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is inside --predictions" in err[0] and not (a / "rep").exists()


def test_a_person_without_a_reconstructed_subject_is_handled(studio, tmp_path):
    """The association gave both reconstructed subjects ground-truth person 0: the user's
    person 0 is scored twice (like the built-in methods), person 1 is listed, nothing fails."""
    from eval.aggregate import method_metrics
    from geometry.camera import subject_truth
    d = studio.data
    X, R, t = d.gt["joints3d_world"], d.cameras["R"], d.cameras["t"]
    f = _write(tmp_path / "p", "boxing_s0", joints3d_world=X, identities="unknown")
    ps = PR.read_predictions([f.parent], [studio.root / "boxing_s0"])
    g, R_subj = subject_truth(X[0], R, t)
    present = np.zeros(g.shape[:2], bool)  # our detector never found it: the prediction is scored anyway
    subjects = [SimpleNamespace(true_subject=0, gt=g, R_subj=R_subj, present=present, preds={}) for _ in range(2)]
    res = SimpleNamespace(name="boxing_s0", subjects=subjects)
    info = PR.attach(res, d, ps)["pred:p"]
    assert info["gt_subjects_not_scored"] == [1] and info["matching"] == [0, 1]
    for sr in subjects:
        m = method_metrics(sr.preds["pred:p"], sr.gt, PR.scored_frames(sr, "pred:p"), 30.0)
        assert m["coverage"] == 1.0 and m["mpjpe_metric_mm"] == pytest.approx(0.0, abs=1e-9)
    assert PR.scored_frames(subjects[0], "flex") is present


def test_unknown_identities_with_fewer_predicted_people(studio, tmp_path):
    """One predicted person (ground-truth person 1's poses, half the frames valid): matched to
    person 1; person 0 gets nothing (coverage 0)."""
    d = studio.data
    X = d.gt["joints3d_world"]
    valid = np.zeros((1, X.shape[1]), bool)
    valid[0, ::2] = True
    f = _write(tmp_path / "one", "boxing_s0", joints3d_world=X[1:], identities="unknown", valid=valid)
    pf = PR.read_predictions([f.parent], [studio.root / "boxing_s0"])[0].files["boxing_s0"]
    matching, cost_mm = PR.match_identities(pf, X, d.cameras["R"], d.cameras["t"])
    assert matching == [None, 0] and cost_mm == [None, 0.0]
    rel = PR.scoring_frame(pf, 0, d.cameras["R"], d.cameras["t"], np.broadcast_to(np.eye(3), d.cameras["R"].shape))
    ok = np.isfinite(rel).all(axis=(-1, -2))
    assert ok.shape == (2, 20) and ok[:, ::2].all() and not ok[:, 1::2].any()

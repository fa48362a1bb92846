"""End-to-end evaluator on a short labels-only sequence."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from eval.run import main
from flex.model import Flex, FlexConfig
from flex.step import export_weights
from synth.render import main as render

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("seqs")
    assert render(["--scene", "boxing", "--cams", "3", "--frames", "40", "--labels-only", "--out", str(root)]) == 0
    w = root.parent / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    return root, w


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_exact_2d_exact_cameras_triangulation_is_exact(setup, tmp_path):
    """With the oracle detector and the oracle association, DLT with the exact cameras
    recovers the ground truth: MPJPE < 1 mm (a known answer for the whole pipeline:
    tracking, identity mapping, camera frames and metrics)."""
    root, w = setup
    out = tmp_path / "rep"
    assert main([str(root), "--out", str(out), "--detector", "gt", "--association", "oracle", "--weights", str(w),
                 "--no-views-ablation"]) == 0
    rep = json.loads((out / "report.json").read_text())
    t1 = rep["table1_mpjpe_mm"]
    assert t1["triangulation_exact"]["mean"] < 1.0
    assert t1["triangulation_perturbed_4pct"]["mean"] > t1["triangulation_exact"]["mean"]
    assert rep["summary"]["methods"]["triangulation_exact"]["mpjpe_mm"] < 1.0
    ident = rep["sequences"]["boxing_s0"]["identity"]
    assert ident["idf1"] > 0.9 and ident["cross_view_accuracy"] == 1.0 and ident["idsw"] >= 0
    z = np.load(out / "boxing_s0" / "flex" / "subject0.npz")
    assert z["joints3d_subj"].shape == (3, 40, 17, 3) and z["R_subj"].shape == (3, 40, 3, 3)
    ok = np.isfinite(z["joints3d_subj"]).all(axis=(-1, -2))
    assert ok.mean() > 0.9  # exact 2D: every subject is present in nearly every view-frame
    # the two frames differ by R_subj: joints3d_subj = R_subj @ joints3d_cam
    np.testing.assert_allclose(np.einsum("ctij,ctnj->ctni", z["R_subj"], z["joints3d_cam"])[ok],
                               z["joints3d_subj"][ok], atol=1e-9)
    assert (out / "boxing_s0" / "flex" / "subject1.bvh").is_file()
    for f in ("report.md", "per_joint.png", "mpjpe_vs_views_visible.png", "mpjpe_over_time_boxing_s0.png"):
        assert (out / f).is_file()
    md = (out / "report.md").read_text()
    assert "| FLEX |" in md and "| FLEX + multi-view 2D fit |" in md and "triangulation (3% perturbed)" in md
    e2 = rep["detection_2d_error"]["gt"]  # the 2D error table, computed for every detector
    assert e2["visible"]["median_px"] == 0.0 and e2["other_occluded"]["detection_rate"] == 1.0
    assert "## 2D detections vs the ground-truth 2D" in md


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_sim_detector_with_flex_association_runs(setup, tmp_path):
    root, w = setup
    out = tmp_path / "rep2"
    assert main([str(root), "--out", str(out), "--weights", str(w)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["views_ablation_mpjpe_mm"]) == {"1", "2", "3"}
    m = rep["sequences"]["boxing_s0"]["methods"]["flex"]
    assert 0 < m["coverage"] <= 1 and m["bone_std_mm"] < 1e-3  # one skeleton: constant bones
    e2 = rep["detection_2d_error"]["sim"]
    assert e2["visible"]["detection_rate"] > 0.8 and e2["other_occluded"]["median_px"] > e2["visible"]["median_px"] > 0


def test_mediapipe_not_installed_is_one_line(setup, monkeypatch, capsys):
    root, w = setup
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe -> ImportError
    assert main([str(root), "--detector", "mediapipe", "--weights", str(w)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install" in err and "mediapipe==0.10.21" in err


def test_mediapipe_skips_labels_only_sequences(setup, tmp_path, monkeypatch, capsys):
    from flex.people import detector
    root, w = setup
    monkeypatch.setattr(detector, "check_available", lambda: None)
    assert main([str(root), "--out", str(tmp_path / "r"), "--detector", "mediapipe", "--weights", str(w)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no sequence could be scored" in err[-1] and "no rendered views" in err[-1]


@pytest.mark.parametrize("args, message", [
    (["/nonexistent/dir"], "does not exist"),
    (["--detector", "alphapose", "synth"], "unknown --detector 'alphapose'"),
    (["--association", "magic", "synth"], "unknown --association 'magic'"),
    (["--detector", "sim,yolo", "synth"], "unknown --detector 'yolo'"),
    (["--boxes", "magic", "synth"], "unknown --boxes 'magic'"),
])
def test_bad_input_one_line(args, message, tmp_path):
    p = subprocess.run([sys.executable, "-m", "eval.run", *args], cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and message in p.stderr, p.stderr


def test_empty_folder_is_refused(tmp_path):
    assert main([str(tmp_path)]) == 2


@pytest.mark.slow  # > 15 s on the 2-core machine
def test_broken_sequence_is_skipped_others_scored(setup, tmp_path):
    import shutil
    root, w = setup
    mixed = tmp_path / "mixed"
    shutil.copytree(root / "boxing_s0", mixed / "boxing_s0")
    bad = mixed / "broken_s1"
    bad.mkdir()
    (bad / "meta.json").write_text("{not json")
    out = tmp_path / "rep3"
    assert main([str(mixed), "--out", str(out), "--weights", str(w), "--detector", "gt", "--no-views-ablation"]) == 1
    rep = json.loads((out / "report.json").read_text())
    assert list(rep["sequences"]) == ["boxing_s0"] and "broken_s1" in next(iter(rep["config"]["skipped"]))


def test_person_never_detected_is_reported_not_a_crash(setup, monkeypatch):
    """A detector that never finds subject 1 in any view and misses subject 0 entirely in
    view 2 (what a real detector does to a person hidden behind the other): the evaluation
    completes; the missing person has no FLEX reconstruction (NaN, coverage 0) and the
    partially seen one keeps its reconstruction from the views that saw it."""
    import eval.pipeline as P
    from eval.aggregate import method_metrics
    from synth.io import read_sequence
    root, w = setup
    import flex
    model = flex.load(str(w))
    d = read_sequence(root / "boxing_s0")
    real = P.run_detector

    def detector(d, cfg):
        kp, info = real(d, cfg)
        kp = kp.copy()
        kp[1] = (np.nan, np.nan, 0.0)
        kp[0, 2] = (np.nan, np.nan, 0.0)
        return kp, info
    monkeypatch.setattr(P, "run_detector", detector)
    res = P.evaluate_sequence(d, model, P.EvalConfig(detector="gt", association="flex"))
    seen = [sr for sr in res.subjects if sr.present.any()]
    assert len(seen) == 1 and not seen[0].present[2].any() and seen[0].present[:2].mean() > 0.9
    unseen = [sr for sr in res.subjects if not sr.present.any()]
    assert len(unseen) == 1 and np.isnan(unseen[0].preds["flex"]).all() and unseen[0].flex_output is None
    assert np.isnan(seen[0].preds["flex_mono_avg"][2]).all() and np.isfinite(seen[0].preds["flex_mono_avg"][0]).any()
    assert method_metrics(unseen[0].preds["flex"], unseen[0].gt, unseen[0].present, res.fps) == {"coverage": 0.0}


def test_averaged_monocular_fk_is_flex_output_layer_fk():
    """eval.baselines.per_view_fk (geometry.kinematics, no model internals) gives exactly
    what FLEX's own FK layer (Flex.fk) gives: the averaged-monocular numbers cannot move."""
    from eval.baselines import per_view_fk
    from geometry.rotations import quat_normalize, quat_to_matrix
    rng = np.random.default_rng(3)
    for C, T in ((1, 13), (3, 30)):
        q = quat_normalize(rng.normal(size=(T, 20, 4)))
        roots = quat_to_matrix(quat_normalize(rng.normal(size=(C, T, 4))))
        bones = rng.uniform(0.1, 0.5, 10)
        with torch.no_grad():
            ref = Flex.fk(torch.tensor(q[None], dtype=torch.float32), torch.tensor(roots[None], dtype=torch.float32),
                          torch.tensor(bones[None], dtype=torch.float32))[0].numpy().astype(float)
        got = per_view_fk(q, roots, bones)
        assert got.shape == (C, T, 17, 3) and np.array_equal(got, ref)


def test_every_registered_method_is_run_and_labelled(setup):
    """The pipeline runs exactly the registry's methods, in its order, and the labels the
    report shows are the registry's."""
    import eval.pipeline as P
    from eval.methods import METHODS, REGISTRY
    from synth.io import read_sequence
    root, w = setup
    import flex
    res = P.evaluate_sequence(read_sequence(root / "boxing_s0"), flex.load(str(w)),
                              P.EvalConfig(detector="gt", association="oracle", views_ablation=False))
    keys = [m.key for m in REGISTRY]
    assert all(list(sr.preds) == keys for sr in res.subjects)
    assert METHODS == {m.key: m.label for m in REGISTRY} and P.METHODS is METHODS


def test_draw_skeletons_draws_bones_with_both_joints_ok():
    from geometry.skeleton import H36M_PARENTS
    from synth.overlay import draw_skeletons
    pose = np.stack([np.linspace(10, 90, 17), np.linspace(10, 90, 17)], -1)
    img = draw_skeletons(np.zeros((100, 100, 3), np.uint8), [pose], (255, 255, 255))
    assert img.any()
    gone = pose.copy()
    gone[:] = np.nan
    assert not draw_skeletons(np.zeros((100, 100, 3), np.uint8), [gone], (255, 255, 255)).any()
    # one joint excluded: only the bones touching it disappear
    ok = np.ones(17, bool)
    ok[16] = False
    part = draw_skeletons(np.zeros((100, 100, 3), np.uint8), [pose], (255, 255, 255), ok=[ok])
    assert part.sum() < img.sum() and H36M_PARENTS[16] >= 0


def test_calibrated_association_and_true_identities(setup):
    """Exact 2D: each triangulation's own calibrated association is right on every
    person-view-frame and its triangulation exact (< 1 mm), with and without true
    identities; the true-identity run is one result per ground-truth person and
    ``true_identity=False`` skips it."""
    import eval.pipeline as P
    from eval.aggregate import method_metrics
    from synth.io import read_sequence
    root, w = setup
    import flex
    d, model = read_sequence(root / "boxing_s0"), flex.load(str(w))
    res = P.evaluate_sequence(d, model, P.EvalConfig(detector="gt", views_ablation=False))
    for name in ("exact", "perturbed_3pct", "perturbed_4pct"):
        assert res.identity["calibrated"][name]["frame_accuracy"] == 1.0
    assert sorted(sr.true_subject for sr in res.subjects_true_identity) == [0, 1]
    for subjects in (res.subjects, res.subjects_true_identity):
        for sr in subjects:
            assert method_metrics(sr.preds["triangulation_exact"], sr.gt, sr.present, res.fps)["mpjpe_mm"] < 1.0
    assert "camera-free" in res.identity["association_of_method"]["flex"]
    assert "exact cameras" in res.identity["association_of_method"]["triangulation_exact_ransac"]
    quick = P.evaluate_sequence(d, model, P.EvalConfig(detector="gt", views_ablation=False, true_identity=False))
    assert quick.subjects_true_identity == []

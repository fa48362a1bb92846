"""The report's identity-vs-reconstruction split and occlusion stress test (eval.aggregate,
eval.markdown, eval.plots, eval.predictions.attach), on hand-built SequenceResults: no
FLEX, no rendering (except the one eval.run test), known MPJPE values.

Every pose is the same made-up skeleton: the root at the origin of the subject-centred
frame and the 16 other joints on a circle of radius R_M about it (z = 0). A prediction is
that pose rotated about z so that every non-root joint moves by the chord d: bone lengths
are unchanged (the evaluation's bone rescale is exactly 1), so MPJPE = 16/17 d exactly."""
import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from eval import aggregate as A
from eval import predictions as PR
from eval.methods import METHODS
from eval.pipeline import SequenceResult, SubjectResult
from eval.report import write_report

C, T, J = 2, 20, 17
R_M = 0.5            # radius of the joint circle (m)
PRED = "pred:mine"   # a user's method, beside the built-in ones
METHOD_KEYS = list(METHODS) + [PRED]
BASE = {"flex": 10.0, "triangulation_exact": 20.0}  # true-identity MPJPE (mm) at k = 0; the others: 30 + 5 i
SLOPE = {"flex": 40.0}  # mm of MPJPE per unit of a sequence's difficulty k; the others: 2
#: (name, scene, band, difficulty k, identity cost mm, le1_share, occluded_share, camera-free low confidence)
SEQS = [("boxing_low_a", "boxing", "low", 0.0, 1.0, 0.05, 0.10, False),
        ("boxing_low_b", "boxing", "low", 1.0, 1.0, 0.10, 0.15, False),
        ("boxing_hard", "boxing", "hard", 2.0, 4.0, 0.30, 0.35, True),
        ("dance_low", "dance", "low", 0.5, 1.0, 0.06, 0.12, False),
        ("dance_hard", "dance", "hard", 3.0, 4.0, 0.40, 0.45, True)]


def pose() -> np.ndarray:
    """(C, T, 17, 3) metres: root at 0, joints 1..16 on the circle of radius R_M."""
    phi = 2 * np.pi * np.arange(1, J) / J
    p = np.zeros((J, 3))
    p[1:, 0], p[1:, 1] = R_M * np.cos(phi), R_M * np.sin(phi)
    return np.broadcast_to(p, (C, T, J, 3)).copy()


def with_mpjpe(gt: np.ndarray, mpjpe_mm: float) -> np.ndarray:
    """gt rotated about z so that its MPJPE (protocol #1, 17 joints, root error 0) is ``mpjpe_mm``."""
    chord = mpjpe_mm * J / (J - 1) / 1000.0  # each non-root joint's error (m)
    a = 2 * np.arcsin(chord / (2 * R_M))
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return gt @ Rz.T


def ti_mpjpe(m: str, k: float, s: int) -> float:
    """The true-identity MPJPE (mm) of method ``m`` on subject ``s`` of a sequence of difficulty k."""
    return BASE.get(m, 30.0 + 5.0 * METHOD_KEYS.index(m)) + SLOPE.get(m, 2.0) * k + 2.0 * s


def seq_ti(m, k):  # mean over the two subjects
    return np.mean([ti_mpjpe(m, k, s) for s in (0, 1)])


def subject(true_subject: int, mm: dict) -> SubjectResult:
    gt = pose()
    return SubjectResult(true_subject=true_subject, gt=gt, preds={m: with_mpjpe(gt, v) for m, v in mm.items()},
                         present=np.ones((C, T), bool), n_views_visible=np.full((T, J), 2),
                         R_subj=np.broadcast_to(np.eye(3), (C, T, 3, 3)).copy())


def assoc(frame_acc: float, low: bool) -> dict:
    return {"frame_accuracy": frame_acc, "cross_view_accuracy": 1.0 if not low else 0.5, "confidence": 0.9 - 0.7 * low,
            "low_confidence": low, "margins": [0.5, 0.4], "switches": [0, int(low)]}


def result(spec, true_identity: bool = True, new_identity: bool = True, occlusion: bool = True) -> SequenceResult:
    name, scene, band, k, cost, le1, occ, low = spec
    ident = {"idsw": 1, "idf1": 0.9, "cross_view_accuracy": 1.0, "per_view": [], "tracker": "robust", "appearance": False}
    if new_identity:
        ident |= {"camera_free": assoc(0.6 if low else 0.95, low),
                  "calibrated": {"exact": assoc(1.0, False), "perturbed_3pct": assoc(0.9, False),
                                 "perturbed_4pct": assoc(0.8, False)},
                  "association_of_method": {m: ("camera-free (FLEX consistency + self-calibrated epipolar)"
                                                if m.startswith("flex") else "calibrated (exact cameras)")
                                            for m in METHODS}}
    res = SequenceResult(name=name, scene=scene, fps=30.0, n_cams=C, identity=ident,
                         subjects=[subject(s, {m: ti_mpjpe(m, k, s) + cost for m in METHOD_KEYS}) for s in (0, 1)],
                         occlusion={"band": band, "le1_share": le1, "occluded_share": occ, "other_share": occ / 2,
                                    "self_share": occ / 4, "out_share": 0.0} if occlusion else {})
    if true_identity:
        res.subjects_true_identity = [subject(s, {m: ti_mpjpe(m, k, s) for m in METHOD_KEYS}) for s in (0, 1)]
    return res


CFG = {"detector": "gt", "association": "flex", "skipped": {}}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The full report (report.json, report.md, plots) of the five sequences with every new field."""
    out = tmp_path_factory.mktemp("ident") / "rep"
    results = [result(s) for s in SEQS]
    rep = A.aggregate(results, CFG | {"sequences": [s[0] for s in SEQS]})
    files = write_report(rep, out, results)
    return rep, json.loads((out / "report.json").read_text()), (out / "report.md").read_text(), out, files


def test_known_offset_gives_known_mpjpe():
    """The construction itself: MPJPE is the requested value, bone rescale 1."""
    from geometry.metrics import mpjpe
    gt = pose()
    assert mpjpe(with_mpjpe(gt, 37.5), gt) == pytest.approx(37.5, abs=1e-9)


def test_true_identity_numbers_and_identity_cost(written):
    _, rep, *_ = written
    for name, scene, band, k, cost, *_ in SEQS:
        e = rep["sequences"][name]
        for m in METHOD_KEYS:
            assert e["methods_true_identity"][m]["mpjpe_mm"] == pytest.approx(seq_ti(m, k), abs=1e-6)
            assert e["methods"][m]["mpjpe_mm"] == pytest.approx(seq_ti(m, k) + cost, abs=1e-6)
            assert e["identity_cost_mpjpe_mm"][m] == pytest.approx(cost, abs=1e-6)
            assert [s["mpjpe_mm"] for s in e["methods_true_identity"][m]["per_subject"]] == \
                pytest.approx([ti_mpjpe(m, k, 0), ti_mpjpe(m, k, 1)], abs=1e-6)
    t1, tti, tc = rep["table1_mpjpe_mm"], rep["table1_true_identity_mpjpe_mm"], rep["table1_identity_cost_mm"]
    # boxing: k = 0, 1, 2 with costs 1, 1, 4; dance: k = 0.5, 3 with costs 1, 4
    for m in METHOD_KEYS:
        box = np.mean([seq_ti(m, k) for k in (0, 1, 2)])
        dance = np.mean([seq_ti(m, k) for k in (0.5, 3)])
        assert tti[m]["boxing"] == pytest.approx(box, abs=1e-6) and tti[m]["dance"] == pytest.approx(dance, abs=1e-6)
        assert tti[m]["mean"] == pytest.approx((box + dance) / 2, abs=1e-6)
        assert tc[m]["boxing"] == pytest.approx(2.0, abs=1e-6) and tc[m]["dance"] == pytest.approx(2.5, abs=1e-6)
        assert tc[m]["mean"] == pytest.approx(2.25, abs=1e-6)
        assert t1[m]["mean"] - tti[m]["mean"] == pytest.approx(2.25, abs=1e-6)
    flex_ti = rep["summary"]["methods_true_identity"]["flex"]["mpjpe_mm"]
    assert flex_ti == pytest.approx(np.mean([seq_ti("flex", s[3]) for s in SEQS]), abs=1e-6)
    low = rep["by_occlusion_band"]["low"]
    assert low["mpjpe_mm_true_identity"]["flex"] == pytest.approx(np.mean([seq_ti("flex", k) for k in (0, 1, 0.5)]), abs=1e-6)
    assert low["mpjpe_mm"]["flex"] == pytest.approx(32.0, abs=1e-6)  # 11 + 40 k + 1, k = 0, 1, 0.5


def test_band_by_scene_cells(written):
    _, rep, *_ = written
    bs = rep["by_occlusion_band_and_scene"]
    assert list(bs) == ["low", "hard"] and sorted(bs["low"]) == ["boxing", "dance"]
    cell = bs["low"]["boxing"]
    assert cell["sequences"] == 2 and cell["names"] == ["boxing_low_a", "boxing_low_b"]
    assert cell["mean_le1_share"] == pytest.approx(0.075) and cell["mean_occluded_share"] == pytest.approx(0.125)
    for m in METHOD_KEYS:
        assert cell["mpjpe_mm"][m] == pytest.approx(np.mean([seq_ti(m, 0), seq_ti(m, 1)]) + 1.0, abs=1e-6)
        assert cell["mpjpe_mm_true_identity"][m] == pytest.approx(np.mean([seq_ti(m, 0), seq_ti(m, 1)]), abs=1e-6)
        hard = bs["hard"]["dance"]
        assert hard["mpjpe_mm"][m] == pytest.approx(seq_ti(m, 3) + 4.0, abs=1e-6) and hard["sequences"] == 1
    assert bs["hard"]["dance"]["mean_le1_share"] == pytest.approx(0.40)


def test_breaking_points(written):
    """FLEX: low band 32 mm at mean le1 0.07, hard 115 mm at 0.35; 2 x 32 = 64 is crossed at
    0.07 + (64 - 32) / (115 - 32) x 0.28. Exact triangulation: 23 -> 30 mm, never 2x."""
    _, rep, md, *_ = written
    bp = rep["breaking_point_le1_share"]
    f = bp["flex"]
    assert f["lowest_band"] == "low" and f["lowest_band_mpjpe_mm"] == pytest.approx(32.0) and f["threshold_mm"] == pytest.approx(64.0)
    assert f["le1_share"] == pytest.approx(0.07 + 32 / 83 * 0.28) and (f["band_before"], f["band_after"]) == ("low", "hard")
    tri = bp["triangulation_exact"]
    assert tri["le1_share"] is None and tri["max_ratio"] == pytest.approx(30.0 / 23.0)
    assert f"FLEX: exceeds 64.0 mm (2x 32.0 mm in the low band) from le1_share {0.07 + 32 / 83 * 0.28:.3f}" in md
    assert f"{METHODS['triangulation_exact']}: does not break within the measured range" in md


def test_low_confidence_sequences_and_warning_rows(written):
    _, rep, md, *_ = written
    ident = rep["summary"]["identity"]
    assert ident["low_confidence_sequences"] == ["boxing_hard", "dance_hard"]
    assert ident["n_sequences_camera_free"] == 5
    assert ident["mean_frame_accuracy"]["camera_free"] == pytest.approx((3 * 0.95 + 2 * 0.6) / 5)
    assert ident["mean_frame_accuracy"]["calibrated_exact"] == pytest.approx(1.0)
    assert ident["mean_frame_accuracy"]["calibrated_perturbed_3pct"] == pytest.approx(0.9)
    assert ident["mean_camera_free_confidence"] == pytest.approx((3 * 0.9 + 2 * 0.2) / 5)
    assert "2 of 5 sequences have a low-confidence camera-free association: boxing_hard, dance_hard" in md
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines()
            if ln.startswith("| ") and ln.count("|") == 8 and "frame acc" not in ln}
    assert "WARNING" in rows["boxing_hard"] and "WARNING" in rows["dance_hard"] and "WARNING" not in rows["dance_low"]
    assert rows["boxing_hard"].startswith("| boxing_hard | 0.600 | 0.500 | 0.200 | 1.000 | 0.900 |")
    assoc = rep["summary"]["association_of_method"]
    assert assoc[PRED] == "the method's own (file)" and assoc["flex"].startswith("camera-free")
    assert "- camera-free (FLEX consistency + self-calibrated epipolar): FLEX, " in md
    assert "- the method's own (file): mine" in md


def test_report_md_tables_and_plot(written):
    rep, _, md, out, files = written
    assert "| method | boxing | boxing true ids | boxing identity cost | dance |" in md
    t1, tti = rep["table1_mpjpe_mm"]["flex"], rep["table1_true_identity_mpjpe_mm"]["flex"]
    assert f"| FLEX | {t1['boxing']:.1f} | {tti['boxing']:.1f} | +2.0 | {t1['dance']:.1f} | {tti['dance']:.1f} | +2.5 |" in md
    assert "## Stress test: MPJPE by occlusion band and scene" in md and "### mine" in md
    low = rep["by_occlusion_band_and_scene"]["low"]["boxing"]["mpjpe_mm"]["flex"]
    low_ti = rep["by_occlusion_band_and_scene"]["low"]["boxing"]["mpjpe_mm_true_identity"]["flex"]
    assert f"| low: 3 seq, 12% occluded, 7.0% seen by <= 1 camera | {low:.1f} ({low_ti:.1f}) |" in md
    png = out / "mpjpe_vs_single_view_share.png"
    assert png in files and png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "`mpjpe_vs_single_view_share.png`" in md


#: report.json's keys before the true-identity and stress-test parts
OLD_TOP = {"config", "detector", "detection_2d_error", "summary", "table1_mpjpe_mm", "views_ablation_mpjpe_mm",
           "per_joint_mpjpe_mm", "mpjpe_by_views_visible_mm", "joint_counts_by_views_visible", "identity",
           "by_occlusion_band", "sequences"}
OLD_SEQ = {"scene", "n_cams", "identity", "identity_per_view", "views_ablation_mpjpe_mm", "methods", "occlusion"}


def _all_keys(obj):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from _all_keys(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _all_keys(v)


def test_results_without_the_new_fields_keep_the_old_keys(tmp_path):
    """Older results (no subjects_true_identity, no association records) and no occlusion
    bands: exactly the keys the report had, the old Table 1, no plot of the single-view share."""
    results = [result(s, true_identity=False, new_identity=False, occlusion=False) for s in SEQS[:3]]
    files = write_report(A.aggregate(results, CFG | {"sequences": [s[0] for s in SEQS[:3]]}), tmp_path, results)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert set(rep) == OLD_TOP and set(rep["summary"]) == {"methods", "method_labels", "identity", "identity_by_tracker"}
    assert set(rep["summary"]["identity"]) == {"idsw", "idf1", "cross_view_accuracy"}
    assert all(set(e) == OLD_SEQ for e in rep["sequences"].values()) and rep["by_occlusion_band"] == {}
    assert not any("true_identity" in k for k in _all_keys(rep))
    md = (tmp_path / "report.md").read_text()
    assert "| method | boxing | mean |" in md and "true ids" not in md and "WARNING" not in md
    assert "Stress test" not in md and "Cross-view association per sequence" not in md
    assert not (tmp_path / "mpjpe_vs_single_view_share.png").exists() and files


def test_bands_without_true_identities(tmp_path):
    """Occlusion bands but no true-identity results: the band x scene cells and the plot
    (one panel), no true-identity key anywhere and no brackets in the band tables."""
    results = [result(s, true_identity=False, new_identity=False) for s in SEQS]
    rep = A.aggregate(results, CFG | {"sequences": [s[0] for s in SEQS]})
    write_report(rep, tmp_path, results)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert set(rep) == OLD_TOP | {"by_occlusion_band_and_scene", "breaking_point_le1_share"}
    assert not any("true_identity" in k for k in _all_keys(rep))
    assert rep["by_occlusion_band_and_scene"]["hard"]["boxing"]["mpjpe_mm"]["flex"] == pytest.approx(seq_ti("flex", 2) + 4.0)
    md = (tmp_path / "report.md").read_text()
    cell = rep["by_occlusion_band_and_scene"]["hard"]["boxing"]["mpjpe_mm"]["flex"]
    assert f"% seen by <= 1 camera | {cell:.1f} |" in md
    assert (tmp_path / "mpjpe_vs_single_view_share.png").is_file()


def test_attach_fills_the_true_identity_subjects():
    """attach: the prediction for ground-truth person s goes to the true-identity subject
    whose true_subject is s (here listed in reversed order), besides the pipeline's."""
    from types import SimpleNamespace
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2, T, J, 3))  # (S, T, 17, 3) world metres
    R = np.broadcast_to(np.eye(3), (C, T, 3, 3)).copy()
    t = np.zeros((C, T, 3))
    d = SimpleNamespace(gt={"joints3d_world": X}, cameras={"R": R, "t": t})
    pf = PR.PredictionFile(path=Path("p/seq.npz"), sequence="seq", form="world", joints=X, identities="ground_truth")
    ps = PR.PredictionSet(folder=Path("p"), name="mine", files={"seq": pf})
    mk = lambda s: SimpleNamespace(true_subject=s, R_subj=R, preds={}, present=np.ones((C, T), bool))  # noqa: E731
    res = SimpleNamespace(name="seq", subjects=[mk(0), mk(0)], subjects_true_identity=[mk(1), mk(0)])
    PR.attach(res, d, [ps])
    for sr in res.subjects + res.subjects_true_identity:
        want = X[sr.true_subject] - X[sr.true_subject][:, :1]
        np.testing.assert_allclose(sr.preds[PRED], np.broadcast_to(want, (C, T, J, 3)), atol=1e-12)
    missing = SimpleNamespace(name="other", subjects=[mk(0)], subjects_true_identity=[mk(0), mk(1)])
    PR.attach(missing, d, [ps])
    assert all(np.isnan(sr.preds[PRED]).all() for sr in missing.subjects_true_identity)


def test_run_warns_about_low_confidence(tmp_path, monkeypatch):
    """eval.run: one warning line on stderr naming the low-confidence sequences; exit code 0."""
    import torch

    import eval.pipeline as P
    from eval.run import main
    from flex.model import Flex, FlexConfig
    from flex.step import export_weights
    from synth.render import main as render
    root = tmp_path / "root"
    assert render(["--scene", "boxing", "--cams", "2", "--frames", "20", "--labels-only", "--out", str(root)]) == 0
    w = tmp_path / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    monkeypatch.setattr(P, "evaluate_sequence", lambda d, model, cfg: result((d.path.name,) + SEQS[2][1:]))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main([str(root), "--out", str(tmp_path / "rep"), "--detector", "gt", "--weights", str(w)])
    assert rc == 0
    lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("warning: camera-free")]
    assert lines == ["warning: camera-free association has low confidence on 1 sequence(s): boxing_s0 "
                     "(identities may be wrong there; see report.md)"]

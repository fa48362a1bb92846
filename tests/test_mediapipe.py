"""BlazePose in tracked crops (flex/people/detector.py) and the evaluator's sequence layer over it
(eval/mediapipe_detector.py: oracle boxes, labelling, cache) on a tiny rendered sequence."""
import json

import numpy as np
import pytest

pytest.importorskip("bpy", reason="rendering the test sequence needs bpy")
pytest.importorskip("mediapipe", reason="the [detector] extra is not installed (see pyproject.toml)")

import torch  # noqa: E402

from eval import mediapipe_detector as MD  # noqa: E402
from flex.people import detector as PD  # noqa: E402
from eval.run import main as eval_main  # noqa: E402
from flex.model import Flex, FlexConfig  # noqa: E402
from flex.step import export_weights  # noqa: E402
from geometry.skeleton import H36M_FLIP, H36M_JOINTS  # noqa: E402
from geometry.detections import body_size_px  # noqa: E402
from synth.io import read_sequence  # noqa: E402
from synth.render import main as render  # noqa: E402

pytestmark = pytest.mark.blender
FRAMES = 14  # FLEX's receptive field is 13 frames (the end-to-end run needs it)


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("mp")
    assert render(["--scene", "boxing", "--cams", "2", "--frames", str(FRAMES), "--res", "320x240",
                   "--out", str(root / "seqs")]) == 0
    w = root / "tiny.pt"
    torch.manual_seed(0)
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {"note": "untrained, for tests"})
    return root, root / "seqs" / "boxing_s0", w


def _good_share(kp, d):
    """Per subject: share of its visible joints (code 0) detected within 10% of body size."""
    j2, vis = d.gt["joints2d"], d.gt["visibility"]
    err = np.linalg.norm(kp[..., :2] - j2, axis=-1) / body_size_px(j2)[..., None]
    ok = np.isfinite(err) & (kp[..., 2] > 0)
    return [float(((err[s] < 0.1) & ok[s] & (vis[s] == 0)).sum() / max((vis[s] == 0).sum(), 1)) for s in range(len(kp))]


def test_mapping_table():
    """The documented 33 -> 17 mapping: direct joints copy their landmark, derived ones
    follow the stated fractions, confidence = the minimum of the landmarks used."""
    rng = np.random.default_rng(0)
    lm = np.concatenate([rng.uniform(0, 300, (33, 2)), rng.uniform(0.2, 1, (33, 1))], -1)
    kp = PD.landmarks_to_h36m(lm)
    J = {n: i for i, n in enumerate(H36M_JOINTS)}
    assert np.allclose(kp[J["l_wrist"]], lm[PD.L_WRIST]) and np.allclose(kp[J["r_ankle"]], lm[PD.R_ANKLE])
    pel, tho = 0.5 * (lm[23, :2] + lm[24, :2]), 0.5 * (lm[11, :2] + lm[12, :2])
    assert np.allclose(kp[J["pelvis"], :2], pel) and np.allclose(kp[J["thorax"], :2], tho)
    assert np.allclose(kp[J["spine"], :2], pel + PD.SPINE_FRAC * (tho - pel))
    assert np.allclose(kp[J["neck"], :2], tho + PD.NECK_FRAC * (lm[0, :2] - tho))
    assert np.isclose(kp[J["pelvis"], 2], min(lm[23, 2], lm[24, 2]))
    assert np.isclose(kp[J["head"], 2], lm[[7, 8, 11, 12], 2].min())


def test_oracle_and_tracks_boxes(seq):
    """Both box modes give (S, C, T, 17, 3) in the simulated detector's format. With oracle
    boxes, most visible joints of a subject are within 10% of its body size (measured on this
    320x240 sequence: 0.79 / 0.95 of the visible joints of subjects 0 / 1; tracked boxes
    0.78 / 0.65); left/right is the person's own (the mirrored skeleton is much worse)."""
    _, path, _ = seq
    d = read_sequence(path)
    S, C, T = d.gt["visibility"].shape[:3]
    out = {}
    for boxes in ("oracle", "tracks"):
        kp, info = MD.detect_sequence(path, S, C, T, boxes=boxes)
        assert kp.shape == (S, C, T, 17, 3) and not info["cached"]
        conf = kp[..., 2]
        assert ((conf >= 0) & (conf <= 1)).all()
        assert np.isnan(kp[conf == 0][:, :2]).all() and np.isfinite(kp[conf > 0][:, :2]).all()
        assert info["n_view_frames"] == C * T and info["ms_per_crop"] > 0
        out[boxes] = _good_share(kp, d)
        print(boxes, "good share per subject", np.round(out[boxes], 3),
              f"{info['ms_per_view_frame']:.0f} ms/view-frame, {info['ms_per_crop']:.1f} ms/crop")
    assert max(out["oracle"]) > 0.8
    assert max(out["tracks"]) > 0.5
    kp = MD.detect_sequence(path, S, C, T, boxes="oracle")[0]
    assert max(_good_share(kp[:, :, :, H36M_FLIP], d)) < max(out["oracle"]) - 0.2


def test_cache_written_and_reused(seq, tmp_path, monkeypatch):
    """The second call reads the cache and never builds the model; a read-only sequence
    folder puts the cache in cache_dir/<sequence>/ instead."""
    _, path, _ = seq
    S, C, T = 2, 2, FRAMES
    kp1, _ = MD.detect_sequence(path, S, C, T, boxes="oracle")
    assert (path / "detections_mediapipe_oracle.npz").is_file()

    def no_model(*a, **k):
        raise AssertionError("the detector ran again")
    monkeypatch.setattr(MD, "BlazePose", no_model)
    kp2, info = MD.detect_sequence(path, S, C, T, boxes="oracle")
    assert info["cached"]
    np.testing.assert_array_equal(kp1, kp2)
    # read-only folder -> cache_dir (tracks mode, not cached beside the sequence yet)
    monkeypatch.undo()
    (path / "detections_mediapipe_tracks.npz").unlink(missing_ok=True)
    monkeypatch.setattr(MD, "is_writable", lambda folder: False)
    _, info = MD.detect_sequence(path, S, C, T, boxes="tracks", cache_dir=tmp_path)
    assert info["cache"] == str(tmp_path / "boxing_s0" / "detections_mediapipe_tracks.npz") and not info["cached"]
    assert not (path / "detections_mediapipe_tracks.npz").exists()
    monkeypatch.setattr(MD, "BlazePose", no_model)
    assert MD.detect_sequence(path, S, C, T, boxes="tracks", cache_dir=tmp_path)[1]["cached"]


def test_end_to_end_compare_detectors(seq, tmp_path):
    """``eval.run --detector sim,gt,mediapipe``: FLEX and the baselines on each detector and
    the 2D error table; a labels-only sequence beside the rendered one is skipped with a
    reason; a single ``--detector mediapipe`` run writes the usual report plus the table."""
    root, path, w = seq
    assert render(["--scene", "boxing", "--cams", "2", "--frames", str(FRAMES), "--seed", "1", "--labels-only",
                   "--out", str(root / "seqs")]) == 0
    out = tmp_path / "cmp"
    # exit 1: the labels-only sequence was skipped (the rendered one is scored)
    assert eval_main([str(root / "seqs"), "--out", str(out), "--detector", "sim,gt,mediapipe", "--boxes", "oracle",
                      "--weights", str(w), "--no-views-ablation"]) == 1
    rep = json.loads((out / "report.json").read_text())
    assert rep["config"]["detectors"] == ["sim", "gt", "mediapipe"]
    assert all(rep["config"]["sequences"][d] == ["boxing_s0"] for d in ("sim", "gt", "mediapipe"))
    assert "no rendered views" in next(iter(rep["config"]["skipped"]["mediapipe"].values()))
    e2 = rep["detection_2d_error"]
    assert e2["gt"]["visible"]["median_px"] == 0.0 and e2["gt"]["visible"]["detection_rate"] == 1.0
    assert 0 < e2["mediapipe"]["visible"]["median_px"] < 20 and e2["mediapipe"]["visible"]["detection_rate"] > 0.5
    assert rep["by_detector"]["mediapipe"]["detector"]["oracle_boxes"] is True
    md = (out / "report.md").read_text()
    assert md.count("## Table 1 with detector") == 3 and "ORACLE boxes" in md and "other-person-occluded" in md
    for d in ("sim", "gt", "mediapipe"):
        assert (out / d / "report.md").is_file()

    out1 = tmp_path / "single"
    assert eval_main([str(path), "--out", str(out1), "--detector", "mediapipe", "--weights", str(w),
                      "--no-views-ablation"]) == 0
    rep1 = json.loads((out1 / "report.json").read_text())
    assert rep1["detector"]["label"].endswith("tracked boxes") and rep1["detector"]["ms_per_crop"] > 0
    assert set(rep1["detection_2d_error"]["mediapipe"]) == {"visible", "self_occluded", "other_occluded"}
    assert np.isfinite(rep1["table1_mpjpe_mm"]["flex"]["mean"])
    assert "## 2D detections vs the ground-truth 2D" in (out1 / "report.md").read_text()


def test_ghost_rule_and_appearance_on_real_detections(seq):
    """The ghost rule on constructed landmarks: all on the other body -> ghost, a third off
    it -> kept (GHOST_SHARE 0.8); and on the rendered sequence, every detection carries an
    appearance descriptor, and the two boxers (different outfits) are farther apart in
    appearance than one boxer from himself a few frames later in the same view."""
    from flex.people.appearance import distance
    mask = np.zeros((100, 100), bool)
    mask[20:80, 20:80] = True
    lm = np.zeros((33, 3))
    lm[:, 0], lm[:, 1] = np.linspace(25, 75, 33), 50
    assert PD._is_ghost(lm, mask)
    lm[:11, 1] = 95  # 11 of 33 landmarks below the other body
    assert not PD._is_ghost(lm, mask)
    assert not PD._is_ghost(lm, np.zeros_like(mask))
    _, path, _ = seq
    d = read_sequence(path)
    S, C, T = d.gt["visibility"].shape[:3]
    kp, info = MD.detect_sequence(path, S, C, T, boxes="oracle")
    app = info["appearance"]
    found = (kp[..., 2] > 0).any(-1)
    assert app.shape[:3] == (S, C, T) and np.isfinite(app[found]).any(-1).all()
    both = found[0] & found[1]
    same = [distance(app[s, c, t], app[s, c, t + 3]) for s in range(S) for c in range(C) for t in range(T - 3)
            if found[s, c, t] and found[s, c, t + 3]]
    other = [distance(app[0, c, t], app[1, c, t]) for c in range(C) for t in range(T) if both[c, t]]
    assert np.nanmedian(other) > np.nanmedian(same) + 0.1

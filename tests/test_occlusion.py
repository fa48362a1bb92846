"""Occlusion statistics, difficulty bands and the rig search (synth.occlusion, synth.difficulty)."""
import json

import numpy as np
import pytest

from synth.cameras import make_rig
from synth.difficulty import search_sequence
from synth.motion.library import make_scene
from synth.occlusion import BANDS, HARD_MIN_RUN_S, Difficulty, band_of, cameras_seeing, longest_run, occlusion_stats
from synth.render import main as render
from synth.sequence import build_sequence


def test_longest_run_known_values():
    m = np.array([[0, 1, 1, 0, 1, 1, 1, 0], [1, 1, 1, 1, 1, 1, 1, 1], [0] * 8], bool)
    np.testing.assert_array_equal(longest_run(m), [3, 8, 0])
    np.testing.assert_array_equal(longest_run(m.T, axis=0), [3, 8, 0])


def test_stats_known_values():
    """2 subjects x 4 cameras x 10 frames x 17 joints, built by hand: subject 0 joint 3 is
    hidden by the other person in cameras 1-3 for frames 2..7 (6 frames seen by one camera),
    subject 1 joint 5 is out of frame in every camera for frames 0..1 and self-occluded in
    camera 0 for all frames."""
    v = np.zeros((2, 4, 10, 17), np.uint8)
    v[0, 1:, 2:8, 3] = 2
    v[1, :, 0:2, 5] = 3
    v[1, 0, 2:, 5] = 1
    st = occlusion_stats(v, fps=10.0)
    n = v.size
    assert st["other_share"] == round(18 / n, 5) and st["out_share"] == round(8 / n, 5)
    assert st["self_share"] == round(8 / n, 5)
    assert st["occluded_share"] == round(34 / n, 5)
    # joint-frames seen by <= 1 camera: s0 j3 frames 2..7 (one camera) and s1 j5 frames 0..1 (none)
    assert st["le1_share"] == round(8 / (2 * 10 * 17), 5)
    assert st["longest_le1_run_frames"] == 6 and st["longest_le1_run_s"] == 0.6
    assert st["longest_le1_run_frames_per_joint"][3] == 6 and st["longest_le1_run_frames_per_joint"][5] == 2
    hist = np.array(st["cams_seeing_hist"])
    assert hist.shape == (5,) and abs(hist.sum() - 1) < 1e-4
    assert hist[0] == round(2 / 340, 5) and hist[1] == round(6 / 340, 5) and hist[3] == round(8 / 340, 5)
    assert cameras_seeing(v)[0, 4, 3] == 1 and cameras_seeing(v)[1, 5, 5] == 3


def test_difficulty_parse_and_miss():
    assert Difficulty.parse("HARD").band == "hard" and Difficulty.parse("0.3").target == 0.3
    for bad in ("extreme", "0", "1.5", "-0.1"):
        with pytest.raises(ValueError, match="occlusion"):
            Difficulty.parse(bad)
    st = {"occluded_share": 0.33, "n_cameras": 4, "longest_le1_run_s": 0.2}
    assert Difficulty(band="hard").miss(st) == pytest.approx(0.05)  # in the share band but no long <=1-view run
    assert Difficulty(band="hard").miss({**st, "longest_le1_run_s": HARD_MIN_RUN_S}) == 0.0
    assert Difficulty(band="medium").miss(st) == pytest.approx(0.03)
    assert Difficulty(target=0.34).miss(st) == 0.0 and Difficulty(target=0.40).miss(st) == pytest.approx(0.05)
    assert band_of({**st, "longest_le1_run_s": 1.0}) == "hard" and band_of(st) == "medium"


def test_knobs_at_zero_are_the_plain_rig():
    """difficulty = axis_pull = 0 must leave make_rig byte-identical (old datasets reproduce)."""
    scene = make_scene("boxing", 3, 60, 25.0)
    a = build_sequence(scene, 4)
    b = build_sequence(scene, 4, rig_difficulty=0.0, rig_axis_pull=0.0)
    for k in ("K", "R", "t"):
        assert getattr(a.cameras, k).tobytes() == getattr(b.cameras, k).tobytes()
    J = np.stack([c.joints3d() for c in scene.clips])
    with pytest.raises(ValueError, match="difficulty"):
        make_rig(4, J, 25.0, rng=np.random.default_rng(0), difficulty=1.5)


def test_knobs_move_occlusion_the_right_way():
    """Boxing, 4 cameras, seeds 0-1: eye-level cameras on the pair axis with tight framing
    hide far more of the other person than high cameras off the axis (measured: other-person
    share 0.17 vs 0.004 on average over seeds 0-3, 250 frames)."""
    for seed in (0, 1):
        scene = make_scene("boxing", seed, 100, 25.0)
        hard = occlusion_stats(build_sequence(scene, 4, rig_difficulty=1, rig_axis_pull=1).visibility, 25.0)
        easy = occlusion_stats(build_sequence(scene, 4, rig_difficulty=-1, rig_axis_pull=-1).visibility, 25.0)
        assert hard["other_share"] > 0.08 > 0.03 > easy["other_share"]
        assert hard["occluded_share"] > easy["occluded_share"] + 0.08


@pytest.mark.slow  # > 15 s on the 2-core machine
@pytest.mark.parametrize("scene_name", ["boxing", "dance", "crossing"])
def test_search_lands_every_band(scene_name):
    """Every scene lands in each band within the default 12 tries (seed 0, 4 cameras,
    150 frames; measured: 1-5 tries), and ``hard`` has a joint seen by <= 1 camera for
    >= 0.5 s. The search is deterministic."""
    scene = make_scene(scene_name, 0, 150, 25.0)
    for band in BANDS:
        seq = search_sequence(scene, 4, band)
        got = seq.occlusion_search
        st = occlusion_stats(seq.visibility, 25.0)
        lo, hi = BANDS[band]
        assert got["landed"] and got["band"] == band and lo <= st["occluded_share"] < hi, (band, got["tries"])
        if band == "hard":
            assert st["longest_le1_run_s"] >= HARD_MIN_RUN_S
        assert seq.name == f"{scene_name}_s0_{band}"
    again = search_sequence(scene, 4, "hard")
    assert again.occlusion_search == seq.occlusion_search
    assert again.cameras.R.tobytes() == seq.cameras.R.tobytes()


def test_unreachable_target_is_reported_not_faked():
    """Target 0.9 is far beyond what any rig reaches: the search spends its tries, keeps the
    closest, and says it did not land."""
    seq = search_sequence(make_scene("crossing", 0, 60, 25.0), 4, "0.9", max_tries=6)
    got = seq.occlusion_search
    assert not got["landed"] and len(got["tries"]) == 6
    best = max(t["occluded_share"] for t in got["tries"])
    assert got["tries"][got["chosen_try"]]["occluded_share"] == best < 0.9


def test_render_occlusion_writes_stats(tmp_path):
    assert render(["--scene", "dance", "--cams", "4", "--frames", "60", "--labels-only", "--occlusion", "low",
                   "--out", str(tmp_path)]) == 0
    path = tmp_path / "dance_s0_low"
    occ = json.loads((path / "meta.json").read_text())["occlusion"]
    assert occ["band"] == "low" and occ["search"]["requested"] == "low" and occ["search"]["landed"]
    assert occ["occluded_share"] < BANDS["low"][1]
    with np.load(path / "gt.npz") as z:
        n = z["n_cams_visible"]
        assert n.shape == (2, 60, 17) and n.max() <= 4
        np.testing.assert_array_equal(n, (z["visibility"] == 0).sum(1))
    # a plain sequence carries the statistics too, with no search
    assert render(["--scene", "dance", "--cams", "2", "--frames", "30", "--labels-only", "--out", str(tmp_path)]) == 0
    occ = json.loads((tmp_path / "dance_s0" / "meta.json").read_text())["occlusion"]
    assert occ["search"] is None and occ["band"] in BANDS and occ["n_cameras"] == 2


@pytest.mark.parametrize("args,message", [
    (["--occlusion", "extreme"], "--occlusion must be one of low, medium, hard"),
    (["--occlusion", "2"], "target share must be in (0, 1)"),
    (["--occlusion", "hard", "--occlusion-tries", "0"], "--occlusion-tries must be >= 1"),
    (["--name", "../x"], "--name must be a plain folder name"),
])
def test_render_bad_occlusion_one_line(args, message, tmp_path, capsys):
    assert render(args + ["--labels-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []

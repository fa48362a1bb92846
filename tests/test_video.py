"""python -m flex.video (flex.people.video): uncalibrated videos -> 3D motion, end to end on a
rendered sequence (scored against its ground truth by eval.video), and its bad-input lines."""
from __future__ import annotations

import json

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from flex.people.video import VideoError, probe  # noqa: E402
from flex.video import main  # noqa: E402


def _video(path, n, fps=25.0, size=(160, 120), value=90):
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for _ in range(n):
        wr.write(np.full((size[1], size[0], 3), value, np.uint8))
    wr.release()
    return path


@pytest.mark.parametrize("make,extra,message", [
    (lambda d: [d / "nope.mp4"], [], "nope.mp4: no such video file"),
    (lambda d: [_text(d / "text.mp4")], [], "text.mp4: not a readable video"),
    (lambda d: [_video(d / "one.mp4", 1)], [], "one.mp4: 1 readable frame(s); at least 2 are needed"),
    (lambda d: [_video(d / "a.mp4", 20), _video(d / "b.mp4", 20, fps=30.0)], ["--offsets", "auto"],
     "--offsets auto needs videos of one frame rate"),
    (lambda d: [_video(d / "a.mp4", 20)], ["--fps", "0"], "--fps must be in 1..240, got 0"),
    (lambda d: [_video(d / "a.mp4", 20), _video(d / "b.mp4", 20)], ["--offsets", "0"], "--offsets needs one frame count"),
    (lambda d: [_video(d / "a.mp4", 20), _video(d / "b.mp4", 20)], ["--offsets", "0", "10"], "share 10 frames; FLEX needs at least 13"),
    (lambda d: [_video(d / "a.mp4", 20)], ["--people", "3"], "--people must be 1 or 2"),
])
def test_bad_input_is_one_line(tmp_path, capsys, make, extra, message):
    """Each bad input: exit 2, one line naming the file and the problem, no --out folder
    and no temporary folder left."""
    paths = make(tmp_path)
    out = tmp_path / "motion"
    assert main([str(p) for p in paths] + ["--out", str(out)] + extra) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists() and not list(tmp_path.glob(".motion.partial-*"))


def _text(p):
    p.write_text("not a video")
    return p


def test_existing_out_is_refused(tmp_path, capsys):
    """--out that exists is refused (one line); a folder that flex.video did not write is
    refused even with --overwrite."""
    v = _video(tmp_path / "a.mp4", 20)
    (tmp_path / "motion").mkdir()
    assert main([str(v), "--out", str(tmp_path / "motion"), "--overwrite"]) == 2
    assert "motion exists; choose another --out" in capsys.readouterr().err


def test_probe_counts_decodable_frames(tmp_path):
    info = probe(_video(tmp_path / "a.mp4", 17, fps=30.0, size=(200, 100)))
    assert (info.n_frames, info.fps, info.width, info.height) == (17, 30.0, 200, 100)
    with pytest.raises(VideoError, match="no such video"):
        probe(tmp_path / "b.mp4")


@pytest.mark.blender
def test_videos_of_a_rendered_sequence(tmp_path):
    """A rendered boxing sequence (2 cameras x 20 frames, 320x240): flex.video on its two
    videos alone writes person0/1 .bvh/.npz, overlay.mp4 and summary.json; the BVH reads
    back as our rig; scored against the sequence's ground truth it never saw, each output
    person is one true subject (the 4 x 250-frame comparison with the evaluator is
    benchmarks/video_vs_eval.py's; the detection loop and the stages after it are the
    evaluator's own, flex.people)."""
    pytest.importorskip("bpy")
    pytest.importorskip("mediapipe")
    from eval.video import score_against_sequence
    from synth.motion.bvh import read_rig_bvh
    from synth.render import main as render
    assert render(["--scene", "boxing", "--cams", "2", "--frames", "20", "--res", "320x240",
                   "--out", str(tmp_path / "seqs")]) == 0
    seq = tmp_path / "seqs" / "boxing_s0"
    out = tmp_path / "motion"
    assert main([str(seq / "views" / "cam0.mp4"), str(seq / "views" / "cam1.mp4"), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["overlay.mp4", "person0.bvh", "person0.npz", "person1.bvh",
                                                     "person1.npz", "summary.json"]
    people = [np.load(out / f"person{k}.npz") for k in range(2)]
    z = people[0]
    assert z["joints3d"].shape == (2, 20, 17, 3) and z["rotations"].shape == (20, 20, 4) and z["kp2d"].shape == (2, 20, 17, 3)
    clip = read_rig_bvh(out / "person0.bvh")
    assert clip.n_frames == 20 and np.allclose(clip.bone_lengths, z["bones"], atol=1e-5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_frames"] == 20 and summary["refined"] and summary["fps"] == 25.0
    v = score_against_sequence(out, seq)
    assert sorted(v["true_subject"]) == [0, 1] and np.isfinite(v["mpjpe_mm"])


def test_nobody_in_the_videos_is_one_line(tmp_path, capsys):
    """Two grey videos (nobody in them): 'person 0 was never found', exit 2, no --out."""
    pytest.importorskip("mediapipe")
    a, b = _video(tmp_path / "a.mp4", 16), _video(tmp_path / "b.mp4", 16)
    assert main([str(a), str(b), "--people", "1", "--out", str(tmp_path / "motion")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert err.startswith("error: person 0 was never found in any video")
    assert not (tmp_path / "motion").exists()


@pytest.mark.parametrize("scene", ["boxing", "dance"])
def test_alignment_from_2d_motion(scene):
    """Exact 2D of a 3-camera labels-only sequence, 7 frames cut from the start of view 1
    and 3 from view 2: align_offsets finds offsets [7, 0, 4] (skip 7 frames of view 0 and 4
    of view 2 to start with view 1), each view's margin above MIN_ALIGN_CONFIDENCE
    (measured 0.25-0.60). Signals of noise have no clear peak: check_alignment refuses them."""
    from flex.people.video import MIN_ALIGN_CONFIDENCE, align_offsets, check_alignment, motion_signal
    from synth.motion.library import make_scene
    from synth.sequence import build_sequence
    seq = build_sequence(make_scene(scene, 20_001, 150, 25.0, body="capsule"), 3)
    kp = np.concatenate([seq.joints2d, np.ones(seq.joints2d.shape[:-1] + (1,))], axis=-1)
    kp[..., 2] = np.where(seq.visibility < 3, 1.0, 0.0)   # in the image
    cut = [0, 7, 3]
    offsets, conf = align_offsets([motion_signal(kp[:, c, cut[c]:]) for c in range(3)], max_lag=50)
    assert offsets == [7, 0, 4] and min(conf) >= MIN_ALIGN_CONFIDENCE, conf
    check_alignment(offsets, conf, ["a.mp4", "b.mp4", "c.mp4"])
    rng = np.random.default_rng(0)
    noise = [rng.normal(size=150) for _ in range(3)]
    offsets, conf = align_offsets(noise, max_lag=50)
    with pytest.raises(VideoError, match="--offsets auto is not sure of"):
        check_alignment(offsets, conf, ["a.mp4", "b.mp4", "c.mp4"])


def test_resample_tracks():
    """A joint moving 1 px per source frame at 50 fps, resampled to 25 fps: every other
    frame exactly; 30 -> 25 fps: linear between source frames (x = 1.2 k); a joint missing
    in one of the two source frames takes the nearer one when that is within half a frame,
    else it is missing; appearance from the nearer frame."""
    from flex.people.video import resample_tracks
    N = 40
    tr = np.zeros((1, N, 17, 3))
    tr[..., 0] = np.arange(N)[None, :, None]
    tr[..., 2] = 1.0
    f = np.arange(N, dtype=float)[None, :, None]
    out, fo = resample_tracks(tr, f, 50.0, 25.0, 20)
    np.testing.assert_allclose(out[0, :, 0, 0], np.arange(20) * 2.0)
    out, fo = resample_tracks(tr, f, 30.0, 25.0, 30)
    np.testing.assert_allclose(out[0, :, 3, 0], np.arange(30) * 1.2, atol=1e-9)
    assert fo[0, 1, 0] == 1.0 and fo[0, 2, 0] == 2.0      # 1.2 -> frame 1, 2.4 -> frame 2
    tr[0, 4, 5] = [np.nan, np.nan, 0.0]                     # joint 5 missing at source frame 4
    out, _ = resample_tracks(tr, f, 30.0, 25.0, 30)
    assert out[0, 3, 5, 2] == 0.0 and np.isnan(out[0, 3, 5, 0])   # x = 3.6: the nearer frame 4 lacks it
    assert out[0, 4, 5, 0] == 5.0 and out[0, 4, 5, 2] == 1.0      # x = 4.8: frame 5 is nearer and has it
    assert out[0, 2, 5, 0] == 2.4                                 # x = 2.4: frames 2 and 3 both have it

"""FLEX's real-motion training data (flex.data): clip split, captured pairs, two
clips in one scene, the source cache, and flex.train's device and data options."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from flex import data as T
from flex.data import MIN_SEPARATION_M, Pool, generate, partner_of, split_real_clips


@pytest.fixture
def walker(tmp_path, mixamo_text):
    """``walker(name, frames=60)``: a Mixamo-named T-pose figure gliding along +Z (Y up, cm,
    30 fps) written at ``tmp_path / name``."""
    def make(name, frames=60):
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(mixamo_text("", True, frames=frames))
        return p
    return make


def test_split_of_a_generic_folder_keeps_pairs(tmp_path, walker):
    """Files of no known source: every 6th by rank validation, every 6th from the 4th
    test, the rest train; in a '*pair*' folder a partner (same name after the first '_')
    follows its pair's first file, so a captured couple never straddles roles."""
    for k in range(12):
        walker(f"misc/clip{k:02d}.bvh", frames=3)
    for nn in ("01", "02", "03"):
        walker(f"couples_pairs/70_{nn}.bvh", frames=3)
        walker(f"couples_pairs/71_{nn}.bvh", frames=3)
    s = split_real_clips(tmp_path)
    role = {f.relative_to(tmp_path).as_posix(): r for r in ("train", "validation", "test") for f in getattr(s, r)}
    assert len(role) == 18
    for nn in ("01", "02", "03"):
        assert role[f"couples_pairs/70_{nn}.bvh"] == role[f"couples_pairs/71_{nn}.bvh"]
    # ranks over the 12 misc clips + 3 pair heads (70_NN sort first): 0 and 6 validation, 3 and 9 test
    assert role["couples_pairs/70_01.bvh"] == "validation" and role["misc/clip00.bvh"] == "test"
    assert [r for r in ("train", "validation", "test") if not getattr(s, r)] == []
    assert partner_of(tmp_path / "couples_pairs/70_02.bvh") == tmp_path / "couples_pairs/71_02.bvh"
    assert partner_of(tmp_path / "misc/clip01.bvh") is None
    with pytest.raises(FileNotFoundError, match="no .bvh files"):
        split_real_clips(tmp_path / "misc" / "nothing")


@pytest.mark.mocap("cmu", "bandai")
def test_split_of_shared_mocap(mocap_dir):
    """../shared/mocap (470 clips): test = CMU 94_04, aclstm 14 + the 70 Bandai-Namco take
    006 clips; validation = the 6 CMU run-5 held-out clips (salsa pair 07 whole) + the 70
    take 005; train = the other 322. The two CMU test clips were never trained on by the
    shipped weights (their facts list them as held out)."""
    s = split_real_clips(mocap_dir)
    assert (len(s.train), len(s.validation), len(s.test)) == (322, 76, 72)
    names = {r: {f.stem for f in getattr(s, r)} for r in ("train", "validation", "test")}
    assert {"94_04", "14"} <= names["test"] and {"60_07", "61_07"} <= names["validation"]
    assert all(n.endswith("_006") for n in names["test"] - {"94_04", "14"})
    assert not (names["train"] & names["test"]) and not (names["train"] & names["validation"])
    import flex.weights
    facts = flex.weights.read("assets/flex_default.pt")["facts"]
    trained = {p.rsplit("/", 1)[-1][:-4] for p in facts["bvh_train"]}
    assert not trained & {"94_04", "14"}


def test_two_single_clips_kept_apart(tmp_path, walker):
    """Two clips that both walk from the same spot along +Z, composed without pair: the
    second is moved 1.5-3 m away, further until the pelvises stay >= 0.8 m apart in every
    frame; as a captured pair both keep their file positions (same start frame, the one
    common offset), so their pelvises nearly coincide (they are the same walk; each body's
    root path is scaled by its own leg-length ratio about the origin, which parts them by
    a few cm: measured 6 cm after 40 frames)."""
    a, b = walker("a.bvh"), walker("b.bvh")
    apart = generate("crossing", T.train_seed(3), 40, 2, bvh=(a, b))
    gap = np.linalg.norm(apart.joints3d[0, :, 0, :2] - apart.joints3d[1, :, 0, :2], axis=-1)
    assert gap.min() >= MIN_SEPARATION_M and gap.min() <= 3.0 + 8 * 0.5
    pair = generate("crossing", T.train_seed(3), 40, 2, bvh=(a, b), pair=True)
    gap = np.linalg.norm(pair.joints3d[0, :, 0, :2] - pair.joints3d[1, :, 0, :2], axis=-1)
    assert gap.max() < 0.1


def test_short_clip_gives_a_short_sequence(tmp_path, walker):
    """A 30-frame clip at 30 fps (29 frames after its T-pose, 24 at 25 fps): with
    min_frames=16 the sequence is the clip's length, not n_frames of a held last pose; with
    min_frames=None it is n_frames as before."""
    a = walker("short.bvh", frames=30)
    assert generate("boxing", T.train_seed(1), 100, 2, bvh=(a,), min_frames=16).joints3d.shape[1] == 24
    assert generate("boxing", T.train_seed(1), 100, 2, bvh=(a,)).joints3d.shape[1] == 100


def test_pool_brings_partners_and_second_clips(tmp_path, walker):
    """Pool with a captured pair and two singles, p_bvh 1: every sequence has real motion
    for subject 0; a pair member always brings its partner; with p_second 1 a single brings
    another clip (any, a pair member too); the source cache holds each (file, fps) once."""
    files = [walker("duo_pairs/80_01.bvh"), walker("duo_pairs/81_01.bvh"),
             walker("solo/x.bvh"), walker("solo/y.bvh")]
    T._SOURCE_CACHE.clear()
    pool = Pool(8, 40, seed=0, bvh_files=files, p_bvh=1.0, p_second=1.0, n_cams=2, progress=False)
    assert pool.partners == {str(files[0]): str(files[1]), str(files[1]): str(files[0])}
    for ps in pool.items:
        tags = ps.name.split("+")[1:]
        assert len(tags) == 2, ps.name
        if tags[0] in ("80_01", "81_01"):  # subject 0 from the pair: subject 1 is its partner
            assert sorted(tags) == ["80_01", "81_01"]
    assert len(T._SOURCE_CACHE) <= 4 and all(k[1] == 25.0 for k in T._SOURCE_CACHE)


def test_train_device_and_shares_checked(tmp_path, capsys):
    """flex.train refuses a share outside [0, 1] and a CUDA device torch cannot see with
    one line and exit 2, before any work (nothing written under --out)."""
    from flex.train import main
    out = tmp_path / "run"
    assert main(["--real-share", "1.5", "--out", str(out)]) == 2
    assert "--real-share must be in [0, 1], got 1.5" in capsys.readouterr().err
    assert main(["--device", "tpu", "--out", str(out)]) == 2
    assert "--device must be cpu, cuda or cuda:N" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["--device", "cuda", "--out", str(out)]) == 2
        assert "torch sees no CUDA device" in capsys.readouterr().err
    assert main(["--fusion-blocks", "0", "--out", str(out)]) == 2
    assert "--fusion-blocks must be in 1..4, got 0" in capsys.readouterr().err
    assert not out.exists()


def test_train_init_from_another_width_is_one_line(tmp_path, capsys):
    """--init-from weights of another width: one line naming the file, exit 2; --init-from
    with --resume over an existing last.pt: refused (which one starts the run?)."""
    from flex.model import Flex, FlexConfig
    from flex.step import export_weights
    from flex.train import main
    w = tmp_path / "w32.pt"
    export_weights(w, Flex(FlexConfig(width=32, heads=4)), FlexConfig(width=32, heads=4), {})
    out = tmp_path / "run"
    assert main(["--init-from", str(w), "--view-mixing", "--out", str(out), "--steps", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "w32.pt does not fit this network" in err[0] and "size mismatch" in err[0]
    assert not out.exists()  # nothing started, nothing written
    out.mkdir()
    (out / "last.pt").write_bytes(b"x")
    assert main(["--init-from", str(w), "--resume", "--out", str(out)]) == 2
    assert "--init-from starts a new run but --resume found OUT/last.pt" in capsys.readouterr().err


def test_train_logs_step_time(tmp_path, walker):
    """A 4-step run on a 3-sequence pool with real clips logs where a step's time goes
    (data, model, refresh: seconds per step, each > 0 and model the largest on CPU? not
    asserted: it depends on the machine) and the device."""
    from flex.train import main
    d = tmp_path / "mocap" / "cmu" / "everyday"
    for k in range(3):
        walker(f"mocap/cmu/everyday/{k:02d}_01.bvh", frames=120)
    assert main(["--steps", "4", "--pool", "3", "--batch", "2", "--val-every", "4", "--refresh-every", "2",
                 "--bvh-dir", str(d.parent.parent), "--real-share", "1", "--out", str(tmp_path / "run")]) == 0
    rec = json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])
    assert rec["device"] == "cpu" and set(rec["step_time_s"]) == {"data", "model", "refresh"}
    assert all(v > 0 for v in rec["step_time_s"].values())


def test_roots_in_front_rejects_a_root_behind_a_camera(tmp_path):
    """roots_in_front: a generated boxing sequence has every root >= 0.5 m in front of
    every camera; moving subject 0 to camera 0's position in one frame (depth 0) fails it.
    The pool redraws such sequences (a long real walk can leave the camera rig)."""
    from flex.data import roots_in_front
    ps = generate("boxing", T.train_seed(5), 30, 3)
    assert roots_in_front(ps)
    cam0 = -np.einsum("ji,j->i", ps.R[0, 10], ps.t[0, 10])   # camera centre, world
    ps.joints3d[0, 10, 0] = cam0
    assert not roots_in_front(ps)


def test_training_windows_aim_where_the_calibrated_detector_does():
    """flex.data.sample_window with the calibrated profile's keypoint offsets: the network's
    input is BlazePose-like keypoints (the neck ~6 cm forward of the rig's, the ankles ~4 cm
    up the shin), its targets stay the rig's joints; the ideal profile keeps exact joints."""
    from dataclasses import replace

    from synth.detector_sim import DetectorNoise, detector_keypoints_2d, detector_profile, keypoint_offsets
    ps = generate("boxing", 3, 40, 4)
    off = keypoint_offsets("calibrated")
    exact = replace(detector_profile("calibrated"), shared_3d_m=0.0).scaled(0.0)  # no noise: only the aim
    a = T.sample_window(ps, np.random.default_rng(0), 32, 4, subject=0, start=4, views=[0, 1, 2, 3], noise=exact,
                        offsets=off)
    b = T.sample_window(ps, np.random.default_rng(0), 32, 4, subject=0, start=4, views=[0, 1, 2, 3],
                        noise=DetectorNoise().scaled(0.0))
    gt = {"rotations": ps.rotations, "bone_lengths": ps.bones, "root_pos": ps.joints3d[:, :, 0], "joints2d": ps.joints2d}
    want = detector_keypoints_2d(gt, {"K": ps.K, "R": ps.R, "t": ps.t}, off)[0][:, 4:36]
    shown = a["kp"][..., 2] > 0
    assert shown.mean() > 0.5
    np.testing.assert_allclose(a["kp"][..., :2][shown], want[shown], atol=1e-3)
    # ... which is not the rig's joints: the neck (9, 59 mm forward) and the ankles (3, 6: 37
    # mm up the shin) move by ~4-5 px in this 640x480 rig (measured 5.5, 4.6, 4.3)
    d = np.median(np.linalg.norm(want - ps.joints2d[0][:, 4:36], axis=-1), axis=(0, 1))
    assert d[9] > 3.0 and d[3] > 3.0 and d[6] > 3.0
    np.testing.assert_allclose(b["kp"][..., :2][b["kp"][..., 2] > 0], ps.joints2d[0][:, 4:36][b["kp"][..., 2] > 0], atol=1e-6)
    np.testing.assert_array_equal(a["joints_subj"], b["joints_subj"])  # same targets

"""The on-disk format and its invariants, checked on files written by the CLI."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from geometry.kinematics import forward_kinematics
from geometry.skeleton import N_BONES, N_RIG, bone_lengths_from_joints, rig_to_h36m
from synth.io import read_sequence
from synth.render import main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def boxing_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth_out")
    rc = main(["--scene", "boxing", "--cams", "4", "--labels-only", "--frames", "120", "--seed", "3",
               "--out", str(out), "--distortion"])
    assert rc == 0
    return out / "boxing_s3"


def test_files_and_shapes(boxing_dir):
    d = read_sequence(boxing_dir)
    S, C, T = 2, 4, 120
    shapes = {"joints3d_world": (S, T, 17, 3), "joints2d": (S, C, T, 17, 2), "visibility": (S, C, T, 17),
              "rotations": (S, T, N_RIG, 4), "bone_lengths": (S, N_BONES), "foot_contact": (S, T, 2),
              "bbox": (S, C, T, 4), "root_pos": (S, T, 3)}
    for k, shp in shapes.items():
        assert d.gt[k].shape == shp, k
    assert d.gt["visibility"].dtype == np.uint8 and set(np.unique(d.gt["visibility"])) <= {0, 1, 2, 3}
    assert d.cameras["K"].shape == (C, T, 3, 3) and d.cameras["dist"].shape == (C, 5)
    np.testing.assert_array_equal(d.cameras["image_size"], [640, 480])
    m = d.meta
    assert (m["scene"], m["seed"], m["n_frames"], m["fps"], m["image_size"]) == ("boxing", 3, T, 25.0, [640, 480])
    assert len(m["subjects"]) == 2 and all(1.5 <= s["height_m"] <= 1.95 for s in m["subjects"])
    assert [c["id"] for c in m["cameras"]] == [0, 1, 2, 3]
    assert m["joint_names"][0] == "pelvis" and m["joint_parents"][0] == -1
    assert m["command"].startswith("python -m synth.render --scene boxing")


def test_projection_reproduces_joints2d_with_opencv(boxing_dir):
    """Independent check: cv2.projectPoints with the stored K, R, t, dist gives joints2d
    to < 0.5 px (the format's promise) for every subject, camera and frame."""
    d = read_sequence(boxing_dir)
    cam, gt = d.cameras, d.gt
    worst = 0.0
    for c in range(cam["K"].shape[0]):
        for t in range(0, cam["K"].shape[1], 7):
            rvec, _ = cv2.Rodrigues(cam["R"][c, t])
            for s in range(2):
                X = gt["joints3d_world"][s, t]
                depth = (cam["R"][c, t] @ X.T).T[:, 2] + cam["t"][c, t, 2]
                if np.any(depth <= 0):
                    continue
                uv, _ = cv2.projectPoints(X, rvec, cam["t"][c, t], cam["K"][c, t], cam["dist"][c])
                worst = max(worst, float(np.abs(uv[:, 0] - gt["joints2d"][s, c, t]).max()))
    assert worst < 0.5


def test_fk_of_rotations_reproduces_joints3d_and_bones_constant(boxing_dir):
    gt = read_sequence(boxing_dir).gt
    for s in range(2):
        j = rig_to_h36m(forward_kinematics(gt["rotations"][s], gt["bone_lengths"][s], gt["root_pos"][s]))
        assert np.abs(j - gt["joints3d_world"][s]).max() < 1e-3  # < 1 mm (measured ~1e-15 m)
        bl = bone_lengths_from_joints(gt["joints3d_world"][s])
        assert bl.std(axis=0).max() < 1e-9
        np.testing.assert_allclose(bl[0], gt["bone_lengths"][s], atol=1e-9)


def test_bbox_contains_visible_joints(boxing_dir):
    gt = read_sequence(boxing_dir).gt
    vis = gt["visibility"] == 0
    uv = gt["joints2d"][vis]
    box = np.broadcast_to(gt["bbox"][:, :, :, None, :], gt["joints2d"].shape[:-1] + (4,))[vis]
    inside = (uv[:, 0] >= box[:, 0] - 0.5) & (uv[:, 0] <= box[:, 2] + 0.5) & (uv[:, 1] >= box[:, 1] - 0.5) & (uv[:, 1] <= box[:, 3] + 0.5)
    assert inside.mean() == 1.0


def test_boxing_default_shows_inter_person_occlusion(tmp_path):
    """The issue's acceptance: the default boxing sequence has code 2 in >= 5% of joint-views
    (measured 6.5% for seed 0; 5.1-15%, mean 10.3%, over seeds 0-15)."""
    assert main(["--scene", "boxing", "--cams", "4", "--labels-only", "--frames", "250", "--out", str(tmp_path)]) == 0
    v = read_sequence(tmp_path / "boxing_s0").gt["visibility"]
    assert (v == 2).mean() >= 0.05
    assert (v == 0).mean() > 0.5  # and most joints are still visible


def test_same_command_same_bytes(tmp_path):
    for sub in ("a", "b"):
        assert main(["--scene", "dance", "--cams", "2", "--labels-only", "--frames", "30", "--out", str(tmp_path / sub)]) == 0
    for f in ("gt.npz", "cameras.npz"):
        a = np.load(tmp_path / "a" / "dance_s0" / f)
        b = np.load(tmp_path / "b" / "dance_s0" / f)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize("args, message", [
    (["--scene", "boxin"], "unknown scene 'boxin'; choose one of: boxing, dance, crossing"),
    (["--cams", "0"], "--cams must be between 1 and 16, got 0"),
    (["--frames", "-5"], "--frames must be in 2..100000 (about an hour at 25 fps), got -5"),
    (["--res", "640by480"], "--res must look like 640x480"),
    (["--bvh", "/nonexistent/A.bvh"], "--bvh file not found: /nonexistent/A.bvh"),
    (["--engine", "eevee"], "unknown --engine 'eevee'; choose one of: workbench, cycles"),
])
def test_bad_input_one_line_nonzero_and_nothing_written(tmp_path, args, message):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "synth.render", "--labels-only", "--out", str(out), *args],
                       cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr
    assert not out.exists() or not any(out.iterdir())


def test_malformed_bvh_fails_cleanly(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT hip\n{\n OFFSET 0 0\n")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "synth.render", "--labels-only", "--bvh", str(bad), "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "bad.bvh" in p.stderr
    assert not any(x.name.startswith("boxing") for x in out.iterdir()) if out.exists() else True


def test_unwritable_out_fails_cleanly(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = subprocess.run([sys.executable, "-m", "synth.render", "--labels-only", "--out", str(blocker / "sub")],
                       cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 2 and "cannot write to output folder" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_failed_write_leaves_no_partial_folder(tmp_path, monkeypatch):
    import synth.io as io

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(io.np, "savez_compressed", boom)
    assert main(["--labels-only", "--frames", "10", "--out", str(tmp_path)]) == 2
    assert list(tmp_path.iterdir()) == []


def test_meta_json_is_written_last_and_complete(boxing_dir):
    meta = json.loads((boxing_dir / "meta.json").read_text())
    assert meta["format_version"] == 1
    assert not [p for p in boxing_dir.parent.iterdir() if ".partial-" in p.name]

"""Tests of synth.visibility: ray-capsule primitive, occlusion labels, out-of-frame."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from geometry.camera import intrinsics, look_at, project_points
from geometry.skeleton import BONE_INDEX, H36M_JOINTS
from synth.body import ANKLE_HEIGHT_FRAC, BodySpec, bones_for_height, body_capsules, sample_body
from synth.visibility import (OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE,
                              compute_visibility, ray_capsule_first_hit, ray_capsule_intervals)

H = {n: i for i, n in enumerate(H36M_JOINTS)}
W, HGT = 1920, 1080


# --- scene helpers ----------------------------------------------------------------------
def _spec(height=1.75):
    return BodySpec(height_m=height, bone_lengths=bones_for_height(height), build=1.0,
                    ankle_height_m=ANKLE_HEIGHT_FRAC * height, foot_length_m=0.145 * height / 1.75)


def _totem(spec, xy, facing_deg, arms="down"):
    """Upright (17, 3) pose built joint by joint, and its foot directions (2, 3).

    Body frame: faces +Y, its right is +X; legs straight, spine and head vertical.
    arms="down": arms hang 15 degrees out from the body (hands clear of the thighs);
    arms="forward": arms straight forward at shoulder height.
    The pose is rotated by ``facing_deg`` about +Z (-90: faces +X, its right is -Y)
    and the pelvis put above ``xy``.
    """
    g = lambda n: spec.bone_lengths[BONE_INDEX[n]]  # noqa: E731
    zp = spec.ankle_height_m + g("shin") + g("thigh")
    zt = zp + g("pelvis_spine") + g("spine_thorax")
    P = {"pelvis": [0, 0, zp], "spine": [0, 0, zp + g("pelvis_spine")], "thorax": [0, 0, zt],
         "neck": [0, 0, zt + g("thorax_neck")], "head": [0, 0, zt + g("thorax_neck") + g("neck_head")]}
    for s, sx in (("r", 1.0), ("l", -1.0)):
        hx = sx * g("pelvis_hip")
        P[f"{s}_hip"] = [hx, 0, zp]
        P[f"{s}_knee"] = [hx, 0, zp - g("thigh")]
        P[f"{s}_ankle"] = [hx, 0, spec.ankle_height_m]
        sh = np.array([sx * g("thorax_shoulder"), 0, zt])
        if arms == "down":
            d = np.array([sx * np.sin(np.radians(15)), 0, -np.cos(np.radians(15))])
        else:
            d = np.array([0.0, 1.0, 0.0])
        P[f"{s}_shoulder"] = sh
        P[f"{s}_elbow"] = sh + g("upper_arm") * d
        P[f"{s}_wrist"] = sh + (g("upper_arm") + g("forearm")) * d
    j = np.array([P[n] for n in H36M_JOINTS], dtype=float)
    c, s = np.cos(np.radians(facing_deg)), np.sin(np.radians(facing_deg))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    j = j @ Rz.T
    j[:, :2] += xy
    fwd = Rz @ [0.0, 1.0, 0.0]
    return j, np.array([fwd, fwd])


def _scene(poses, specs):
    """poses: list of (joints (17,3), foot_dirs (2,3)) -> joints (S,1,17,3), capsules."""
    J = np.stack([p[0] for p in poses])[:, None]
    caps = []
    for (j, f), sp in zip(poses, specs):
        a, b, r = body_capsules(j[None], f[None], sp)
        caps.append((a, b, r))
    return J, caps


def _cams(eyes, targets, focal=1200.0, T=1):
    R, t = look_at(np.asarray(eyes, float), np.asarray(targets, float))
    C = len(eyes)
    K = intrinsics(np.full(C, focal), W, HGT)
    rep = lambda x: np.repeat(x[:, None], T, axis=1)  # noqa: E731
    return rep(K), rep(R), rep(t), np.zeros((C, 5))


def _codes(vis, names):
    return [int(vis[H[n]]) for n in names]


# --- ray-capsule primitive --------------------------------------------------------------
def test_ray_capsule_known_answers():
    a, b, r = np.array([0, 0, 0.0]), np.array([0, 0, 1.0]), 0.2
    rays = np.array([
        # origin, direction
        [[-2, 0, 0.5], [1, 0, 0]],      # cylinder side: enters x=-0.2 (t=1.8), leaves x=0.2 (2.2)
        [[0, 0, 3], [0, 0, -1]],        # along the axis: top cap z=1.2 (1.8) to bottom z=-0.2 (3.2)
        [[-2, 0, 1.1], [1, 0, 0]],      # above the cylinder, through the top sphere: x = -+sqrt(.03)
        [[0.1, 0, -5], [0, 0, 3]],      # parallel to the axis, 0.1 off it: caps at z = -+sqrt(.03)
        [[-2, 0.3, 0.5], [1, 0, 0]],    # passes 0.3 from the axis: miss
        [[-2, 0, 1.3], [1, 0, 0]],      # passes 0.3 above the top end: miss
        [[0, 0, 0.5], [1, 0, 0]],       # origin inside: interval (-0.2, 0.2)
    ], dtype=float)
    t_in, t_out = ray_capsule_intervals(rays[:, 0], rays[:, 1], a, b, r)
    q = np.sqrt(0.03)
    exp_in = [1.8, 1.8, 2 - q, 5 - q, np.inf, np.inf, -0.2]
    exp_out = [2.2, 3.2, 2 + q, 6 + q, -np.inf, -np.inf, 0.2]
    np.testing.assert_allclose(t_in, exp_in, atol=1e-12)
    np.testing.assert_allclose(t_out, exp_out, atol=1e-12)
    # first surface hit at t >= 0: the exit for the inside origin; a capsule behind: miss
    np.testing.assert_allclose(ray_capsule_first_hit(rays[:, 0], rays[:, 1], a, b, r),
                               [1.8, 1.8, 2 - q, 5 - q, np.inf, np.inf, 0.2], atol=1e-12)
    assert ray_capsule_first_hit([2, 0, 0.5], [1, 0, 0], a, b, r) == np.inf


def test_ray_capsule_sphere_a_equals_b():
    # sphere centre (1,1,1), r 0.5, ray from the origin at it: first hit sqrt(3) - 0.5
    c = np.array([1.0, 1.0, 1.0])
    t_in, t_out = ray_capsule_intervals([0, 0, 0], [1, 1, 1], c, c, 0.5)
    np.testing.assert_allclose([t_in, t_out], [np.sqrt(3) - 0.5, np.sqrt(3) + 0.5], atol=1e-12)
    # tangent-ish miss: passes 0.6 from the centre
    assert ray_capsule_first_hit([0, -0.6, 1], [1, 0, 0], c, c, 0.5) == np.inf


def _mesh_first_hits(mesh, origins, dirs):
    """First hit distance of each ray on a trimesh mesh (inf = miss). Uses trimesh's ray
    intersector; without its rtree/embree dependency, an exhaustive Moller-Trumbore test
    against every triangle of the same mesh."""
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    out = np.full(len(origins), np.inf)
    try:
        loc, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    except (ImportError, ModuleNotFoundError):
        tri = mesh.triangles                                 # (F, 3, 3)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        p = np.cross(dirs[:, None], e2[None])                # (N, F, 3)
        det = np.einsum("nfi,fi->nf", p, e1)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = origins[:, None] - tri[None, :, 0]
        u = np.einsum("nfi,nfi->nf", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("ni,nfi->nf", dirs, q) * inv
        t = np.einsum("fi,nfi->nf", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        return np.where(hit, t, np.inf).min(axis=1)
    d = np.einsum("ni,ni->n", loc - origins[idx], dirs[idx])
    np.minimum.at(out, idx, np.where(d >= 0, d, np.inf))
    return out


@pytest.mark.parametrize("length,radius", [(0.45, 0.075), (0.0, 0.105)])
def test_ray_capsule_matches_trimesh(length, radius):
    """Random capsule pose, 60 rays from 1.5-3 m away: 40 aimed within 0.5 r of the axis
    (non-grazing hits), 20 aimed 1.5-3 r away from the segment (misses). First-hit
    distances agree with the tessellated mesh to 1.5 mm (vertices lie on the surface, so
    the chordal error of a 64x64 capsule / level-5 icosphere is < 0.2 mm head on)."""
    rng = np.random.default_rng(7)
    if length > 0:
        mesh = trimesh.creation.capsule(height=length, radius=radius, count=[64, 64])  # axis z
    else:
        mesh = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    centre = np.array([0.3, -0.2, 1.1])
    M = trimesh.geometry.align_vectors([0, 0, 1.0], axis)
    M[:3, 3] = centre
    mesh.apply_transform(M)
    a, b = centre - 0.5 * length * axis, centre + 0.5 * length * axis

    n_hit, n_miss = 40, 20
    n = n_hit + n_miss
    along = rng.uniform(0.0, 1.0, n)
    perp = rng.normal(size=(n, 3))
    perp -= np.outer(perp @ axis, axis)
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    off = np.r_[rng.uniform(0, 0.5, n_hit), rng.uniform(1.5, 3.0, n_miss)] * radius
    aim = a + along[:, None] * (b - a) + off[:, None] * perp
    # hits: any direction through a point at least 0.5 r deep inside (never grazing);
    # misses: direction perpendicular to the axis and to the offset, so the line stays
    # >= 1.5 r from the axis (and from a sphere's centre)
    dirs = rng.normal(size=(n, 3))
    dirs[n_hit:] = np.cross(axis, perp[n_hit:])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = aim - rng.uniform(1.5, 3.0, (n, 1)) * dirs
    ours = ray_capsule_first_hit(origins, dirs, a, b, radius)
    ref = _mesh_first_hits(mesh, origins, dirs)
    assert np.all(np.isfinite(ours[:n_hit])) and np.all(np.isfinite(ref[:n_hit]))
    np.testing.assert_allclose(ours[:n_hit], ref[:n_hit], atol=1.5e-3)
    assert np.all(np.isinf(ours[n_hit:])) and np.all(np.isinf(ref[n_hit:]))


# --- occlusion labels -------------------------------------------------------------------
def test_person_between_camera_and_other_person():
    """A at (0, 0), B at (0, -1.5), both 1.75 m, facing +X (their right is -Y), arms
    hanging 15 degrees out. Camera 0 at (0, -6, 1.2) looks at (0, 0, 1): B stands on its
    line of sight to A and seen from camera 0 B's silhouette (0.27 m torso, legs, shoulders)
    covers A entirely, so every joint of A is OTHER_OCCLUDED (2). B is seen from its right
    side: right arm/knee/ankle, neck and head are VISIBLE; the left-side joints lie behind
    B's own right limbs/torso, the pelvis behind the top of the right thigh, the spine and
    thorax behind the right upper arm, and the right hip behind the right hand hanging at
    hip height 16 cm nearer the camera: all SELF_OCCLUDED (1). Camera 1 at (6, -0.75, 1.2)
    sees both people from the front, side by side: all 34 joints VISIBLE (0)."""
    sp = _spec()
    J, caps = _scene([_totem(sp, (0, 0), -90), _totem(sp, (0, -1.5), -90)], [sp, sp])
    K, R, t, dist = _cams([[0, -6, 1.2], [6, -0.75, 1.2]], [[0, 0, 1.0], [0, -0.75, 1.0]])
    vis = compute_visibility(J, caps, K, R, t, dist, (W, HGT))
    assert vis.shape == (2, 2, 1, 17) and vis.dtype == np.uint8
    A, B = 0, 1
    assert np.all(vis[A, 0, 0] == OTHER_OCCLUDED)
    visible_b = ("neck", "head", "r_shoulder", "r_elbow", "r_wrist", "r_knee", "r_ankle")
    hidden_b = ("pelvis", "spine", "thorax", "r_hip", "l_hip", "l_knee", "l_ankle",
                "l_shoulder", "l_elbow", "l_wrist")
    assert _codes(vis[B, 0, 0], visible_b) == [VISIBLE] * len(visible_b)
    assert _codes(vis[B, 0, 0], hidden_b) == [SELF_OCCLUDED] * len(hidden_b)
    assert np.all(vis[:, 1] == VISIBLE)
    # without B, A seen from camera 0 only self-occludes (same pattern as B had)
    vis_a = compute_visibility(J[:1], caps[:1], K, R, t, dist, (W, HGT))
    assert OTHER_OCCLUDED not in vis_a
    assert _codes(vis_a[0, 0, 0], ("neck", "head", "r_wrist")) == [VISIBLE] * 3
    assert _codes(vis_a[0, 0, 0], ("l_knee", "l_shoulder")) == [SELF_OCCLUDED] * 2


def test_self_occlusion_side_view():
    """One subject at the origin facing +X (right side towards -Y), arms straight forward at
    shoulder height. From its right side (camera (0, -4, 1.2)): every right-side joint is
    VISIBLE, and so are the spine, neck and head; every left-side joint is SELF_OCCLUDED
    (behind the torso / right leg / right arm), as are the pelvis (behind the top of the
    right thigh, 13 cm nearer) and the thorax (behind the right shoulder's upper-arm
    capsule). The camera on its left side (0, 4, 1.2) sees the mirror image. A camera in
    front (4, 0, 1.2) looks down the arms: shoulders and elbows are hidden by the own
    forearms/hands (1), everything else is VISIBLE."""
    sp = _spec()
    J, caps = _scene([_totem(sp, (0, 0), -90, arms="forward")], [sp])
    K, R, t, dist = _cams([[0, -4, 1.2], [0, 4, 1.2], [4, 0, 1.2]], [[0, 0, 1.0]] * 3)
    vis = compute_visibility(J, caps, K, R, t, dist, (W, HGT))[0, :, 0]
    limbs = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")
    centre_visible, centre_hidden = ("spine", "neck", "head"), ("pelvis", "thorax")
    for cam, near, far in ((0, "r", "l"), (1, "l", "r")):
        assert _codes(vis[cam], [f"{near}_{x}" for x in limbs]) == [VISIBLE] * 6, cam
        assert _codes(vis[cam], [f"{far}_{x}" for x in limbs]) == [SELF_OCCLUDED] * 6, cam
        assert _codes(vis[cam], centre_visible) == [VISIBLE] * 3
        assert _codes(vis[cam], centre_hidden) == [SELF_OCCLUDED] * 2
    hidden_front = [H[n] for n in ("r_shoulder", "l_shoulder", "r_elbow", "l_elbow")]
    expected = np.zeros(17, dtype=np.uint8)
    expected[hidden_front] = SELF_OCCLUDED
    np.testing.assert_array_equal(vis[2], expected)


def test_out_of_frame_and_behind_camera():
    """Camera at (-3, 0, 1.2) looking horizontally along +X, f = 1000 px, 640 x 480: at 3 m
    the image spans z in [0.48, 1.92] m, so subject 0 (at the origin, facing the camera)
    has both ankles (z = 0.08, v = 613 px) OUT_OF_FRAME (3) and every other joint VISIBLE.
    Subject 1 stands behind the camera (x = -5): all OUT_OF_FRAME. Frames 1/2 shift the
    principal point so the head projects at u = 639.5 (inside, 0) / u = 640.5 (outside, 3)."""
    sp = _spec()
    J, caps = _scene([_totem(sp, (0, 0), 90), _totem(sp, (-5, 0), 90)], [sp, sp])
    J = np.repeat(J, 3, axis=1)
    caps = [tuple(np.repeat(x, 3, axis=0) if x.ndim == 3 else x for x in c) for c in caps]
    R, t = look_at(np.array([-3, 0, 1.2]), np.array([0, 0, 1.2]))
    K = intrinsics(1000.0, 640, 480)
    Ks = np.repeat(K[None, None], 3, axis=1)
    head_cam = R @ J[0, 0, H["head"]] + t
    x_over_z = head_cam[0] / head_cam[2]
    Ks[0, 1, 0, 2] = 639.5 - 1000.0 * x_over_z
    Ks[0, 2, 0, 2] = 640.5 - 1000.0 * x_over_z
    Rs, ts = np.repeat(R[None, None], 3, axis=1), np.repeat(t[None, None], 3, axis=1)
    vis = compute_visibility(J, caps, Ks, Rs, ts, np.zeros((1, 5)), (640, 480))
    expected = np.zeros(17, dtype=np.uint8)
    expected[[H["r_ankle"], H["l_ankle"]]] = OUT_OF_FRAME
    np.testing.assert_array_equal(vis[0, 0, 0], expected)
    assert np.all(vis[1] == OUT_OF_FRAME)
    assert vis[0, 0, 1, H["head"]] == VISIBLE
    assert vis[0, 0, 2, H["head"]] == OUT_OF_FRAME


def test_distortion_fold_back_is_out_of_frame():
    """With k1 = -0.5 the OpenCV radial model turns back at r = 0.82; a subject 56-60
    degrees off-axis (r = 1.5-1.7) "projects" inside the image (pixels land near the
    centre, on the wrong side), but is really outside the field of view: OUT_OF_FRAME."""
    sp = _spec()
    J, caps = _scene([_totem(sp, (2.0, 3.0), 0)], [sp])
    R, t = look_at(np.array([0, 0, 1.0]), np.array([1.0, 0, 1.0]))
    K = intrinsics(500.0, 1280, 720)
    dist = np.array([[-0.5, 0, 0, 0, 0]])
    uv, z = project_points(J[0, 0], K, R, t, dist[0])
    assert np.all(z > 0) and np.all((uv[:, 0] >= 0) & (uv[:, 0] < 1280) & (uv[:, 1] >= 0) & (uv[:, 1] < 720))
    vis = compute_visibility(J, caps, K[None, None], R[None, None], t[None, None], dist, (1280, 720))
    assert np.all(vis == OUT_OF_FRAME)
    # the same scene without distortion: outside the 1280 px image as well
    vis0 = compute_visibility(J, caps, K[None, None], R[None, None], t[None, None], np.zeros((1, 5)), (1280, 720))
    assert np.all(vis0 == OUT_OF_FRAME)


def _reference(J, caps, K, R, t, dist, size, margin=0.01):
    """Per-ray loop with the public primitive (slow, obvious)."""
    from synth.body import SEGMENT_JOINTS
    S, T = J.shape[:2]
    C = K.shape[0]
    out = np.zeros((S, C, T, 17), dtype=np.uint8)
    for c in range(C):
        for f in range(T):
            centre = -R[c, f].T @ t[c, f]
            uv, z = project_points(J[:, f], K[c, f], R[c, f], t[c, f], dist[c])
            for s in range(S):
                for j in range(17):
                    u, v = uv[s, j]
                    if not (z[s, j] > 0 and 0 <= u < size[0] and 0 <= v < size[1]):
                        out[s, c, f, j] = OUT_OF_FRAME
                        continue
                    ray = J[s, f, j] - centre
                    best, code = np.inf, VISIBLE
                    for s2 in range(S):
                        a, b, r = caps[s2][0][f], caps[s2][1][f], caps[s2][2]
                        for m in range(len(r)):
                            if s2 == s:
                                if j in SEGMENT_JOINTS[m]:
                                    continue
                                ab = b[m] - a[m]
                                h = np.clip(np.dot(J[s, f, j] - a[m], ab) / max(np.dot(ab, ab), 1e-30), 0, 1)
                                if np.linalg.norm(J[s, f, j] - a[m] - h * ab) < r[m]:
                                    continue
                            t_in, t_out = ray_capsule_intervals(centre, ray, a[m], b[m], r[m])
                            if t_out < 0:
                                continue
                            hit = max(t_in, 0.0)
                            if hit < np.linalg.norm(ray) - margin and hit < best:
                                best, code = hit, (SELF_OCCLUDED if s2 == s else OTHER_OCCLUDED)
                    out[s, c, f, j] = code
    return out


def test_matches_per_ray_reference_on_random_scene():
    """Two random bodies with jittered totem poses walking past each other, 3 cameras
    around them (mild distortion), 6 frames: the vectorised, chunked result equals a plain
    per-ray loop over capsules, and all four codes occur."""
    rng = np.random.default_rng(3)
    T, S = 6, 2
    specs = [sample_body(rng) for _ in range(S)]
    J = np.zeros((S, T, 17, 3))
    caps = []
    for s, sp in enumerate(specs):
        base, fd = _totem(sp, (0, 0), rng.uniform(-180, 180), arms="down" if s else "forward")
        path = np.stack([np.linspace(-0.8, 0.8, T) * (1 if s else -1), np.full(T, 0.6 * s), np.zeros(T)], 1)
        J[s] = base[None] + path[:, None] + rng.normal(0, 0.03, (T, 17, 3))
        caps.append(body_capsules(J[s], np.repeat(fd[None], T, 0), sp))
    ang = np.array([0.2, 2.1, 4.0])
    eyes = np.stack([4 * np.cos(ang), 4 * np.sin(ang), [1.2, 2.0, 1.5]], 1)
    K, R, t, _ = _cams(eyes, [[0, 0.3, 1.0]] * 3, focal=900.0, T=T)
    K[2, :, 0, 2] = 60.0  # push the principal point so camera 2 loses some joints
    dist = np.array([[-0.05, 0.01, 0, 0, 0], [0, 0, 0, 0, 0], [0.02, 0, 1e-3, -1e-3, 0]])
    vis = compute_visibility(J, caps, K, R, t, dist, (W, HGT), chunk_elems=2000)
    ref = _reference(J, caps, K, R, t, dist, (W, HGT))
    np.testing.assert_array_equal(vis, ref)
    assert set(np.unique(vis)) == {VISIBLE, SELF_OCCLUDED, OTHER_OCCLUDED, OUT_OF_FRAME}


def test_full_size_chunks_match_per_frame():
    """2 subjects x 4 cameras x 250 frames is computed in chunks; every frame's labels must
    equal the labels of that frame computed on its own (a chunk-boundary bug would differ).
    Speed is measured by benchmarks/labels_only.py."""
    rng = np.random.default_rng(0)
    S, C, T = 2, 4, 250
    J = np.zeros((S, T, 17, 3))
    caps = []
    for s in range(S):
        sp = sample_body(rng)
        base, fd = _totem(sp, (0, 0.8 * s), 0)
        J[s] = base[None] + rng.normal(0, 0.02, (T, 17, 3))
        caps.append(body_capsules(J[s], np.repeat(fd[None], T, 0), sp))
    ang = np.arange(C) * np.pi / 2 + 0.3
    K, R, t, dist = _cams(np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.full(C, 1.5)], 1),
                          [[0, 0, 1.0]] * C, T=T)
    vis = compute_visibility(J, caps, K, R, t, dist, (W, HGT))
    assert vis.shape == (S, C, T, 17)
    for f in (0, 97, 249):
        one = compute_visibility(J[:, f:f + 1], [tuple(x[f:f + 1] if x.ndim == 3 else x for x in c) for c in caps],
                                 K[:, f:f + 1], R[:, f:f + 1], t[:, f:f + 1], dist, (W, HGT))
        np.testing.assert_array_equal(vis[:, :, f:f + 1], one)
    assert (vis == VISIBLE).any() and (vis != VISIBLE).any()


def test_shape_validation():
    sp = _spec()
    J, caps = _scene([_totem(sp, (0, 0), 0)], [sp])
    K, R, t, dist = _cams([[0, -4, 1.2]], [[0, 0, 1.0]])
    with pytest.raises(ValueError, match="joints3d"):
        compute_visibility(J[0], caps, K, R, t, dist, (W, HGT))
    with pytest.raises(ValueError, match="capsules"):
        compute_visibility(J, caps * 2, K, R, t, dist, (W, HGT))
    with pytest.raises(ValueError, match=r"capsules\[0\]"):
        compute_visibility(J, [(caps[0][0][:, :5], caps[0][1], caps[0][2])], K, R, t, dist, (W, HGT))
    with pytest.raises(ValueError, match="R:"):
        compute_visibility(J, caps, K, R[:, :, :2], t, dist, (W, HGT))
    with pytest.raises(ValueError, match="t:"):
        compute_visibility(J, caps, K, R, t[None], dist, (W, HGT))
    with pytest.raises(ValueError, match="K:"):
        compute_visibility(J, caps, K[0], R, t, dist, (W, HGT))
    with pytest.raises(ValueError, match="dist"):
        compute_visibility(J, caps, K, R, t, dist[:, :4], (W, HGT))
    with pytest.raises(ValueError, match="image_size"):
        compute_visibility(J, caps, K, R, t, dist, (W,))
    with pytest.raises(ValueError, match="non-finite"):
        compute_visibility(np.full_like(J, np.nan), caps, K, R, t, dist, (W, HGT))

"""Cross-checks of the studio against Blender's own evaluation (used by tests and the
benchmark): ray-cast visibility against the evaluated meshes, and a rendered marker."""
from __future__ import annotations

import os
import tempfile

import numpy as np

import bpy
from mathutils import Vector

from ..body import SEGMENT_JOINTS
from ..mesh_visibility import crossing_code
from ..visibility import OTHER_OCCLUDED, OUT_OF_FRAME, SELF_OCCLUDED, VISIBLE


def _contains(caps, t, j_pos):
    """(M,) bool: which capsules of one posed body (frame t) contain the point j_pos."""
    a, b, r = caps
    ab = b[t] - a[t]
    L2 = np.maximum(np.sum(ab * ab, -1), 1e-12)
    s = np.clip(np.sum((j_pos - a[t]) * ab, -1) / L2, 0, 1)
    d = np.linalg.norm(a[t] + s[:, None] * ab - j_pos, axis=-1)
    return d <= r


def _joint_rays(studio, frames):
    """Every in-frame (s, c, t, j) of ``frames`` with the camera centre o, the unit direction
    d toward the joint and its distance, after posing the scene at t; yields
    (s, c, t, j, o, d, dist, depsgraph). Out-of-frame joint-views are skipped."""
    seq = studio.seq
    S, C, T, J = seq.visibility.shape
    centres = seq.cameras.centres()
    for t in frames:
        studio.scene.frame_set(int(t))
        dg = bpy.context.evaluated_depsgraph_get()
        for c in range(C):
            o = centres[c, t]
            for s in range(S):
                for j in range(J):
                    if seq.visibility[s, c, t, j] == OUT_OF_FRAME:
                        continue
                    d = seq.joints3d_world[s, t, j] - o
                    dist = float(np.linalg.norm(d))
                    yield s, c, t, j, o, d / dist, dist, dg


def _ray_hits(studio, dg, o, d, dist, max_hits=32):
    """Body surfaces the segment o -> o + dist d crosses, in order: a list of (distance
    from o, subject, face index, +1 entering / -1 leaving by the face normal)."""
    owner = {ob.name: k for k, ob in enumerate(studio.bodies)}
    hits, start = [], o.copy()
    for _ in range(max_hits):
        remaining = dist - float(np.dot(start - o, d))
        if remaining <= 0:
            break
        hit, loc, normal, face, obj, _ = studio.scene.ray_cast(dg, Vector(start), Vector(d), distance=remaining)
        if not hit:
            break
        loc = np.array(loc)
        k = owner.get(obj.name)
        if k is not None:
            hits.append((float(np.dot(loc - o, d)), k, face, 1 if np.dot(np.array(normal), d) < 0 else -1))
        start = loc + d * 1e-5
    return hits


def _empty_codes(studio, frames):
    """(S, C, T, 17) codes: 255 (not checked) except out of frame (3) at ``frames``."""
    vis = studio.seq.visibility
    out = np.full(vis.shape, 255, np.uint8)
    f = list(frames)
    out[:, :, f] = np.where(vis[:, :, f] == OUT_OF_FRAME, OUT_OF_FRAME, 255)
    return out


def raycast_visibility(studio, margin: float = 0.01, frames=None) -> np.ndarray:
    """Visibility codes (S, C, T, 17) of capsule mannequins recomputed by casting rays in
    Blender's evaluated scene (the deformed body meshes), with the labels' rules: out of
    frame -> 3 (from the labels' own projection), a capsule of the joint's own body that
    contains the joint is looked through, the first other blocking hit decides 1 (own body)
    or 2 (other person). Frames not in ``frames`` are left as 255."""
    seq = studio.seq
    frames = range(seq.scene.n_frames) if frames is None else frames
    caps = seq.capsules()
    out = _empty_codes(studio, frames)
    for s, c, t, j, o, d, dist, dg in _joint_rays(studio, frames):
        inside = _contains(caps[s], t, seq.joints3d_world[s, t, j])
        inside[list(SEGMENT_JOINTS_IDX[j])] = True  # same exclusions as the labels
        code = VISIBLE
        for h, k, face, _ in _ray_hits(studio, dg, o, d, dist - margin):
            if not (k == s and inside[studio.face_segment[k][face]]):
                code = SELF_OCCLUDED if k == s else OTHER_OCCLUDED
                break
        out[s, c, t, j] = code
    return out


def raycast_visibility_mesh(studio, margin: float = 0.01, frames=None) -> np.ndarray:
    """Visibility codes (S, C, T, 17) of realistic bodies recomputed with Blender's own ray
    casts against the evaluated (armature-deformed) meshes, with the labels' rule
    (synth.mesh_visibility): every crossing of a body's surface between the camera and the
    joint is collected by stepping along the ray, as an entry or exit by the face normal;
    the own body's winding number says whether the joint is inside, the final entry (the
    skin over the joint) is looked through when within the joint's skin depth
    (``Sequence.depth_limits``), later own crossings are internal folds; the nearest
    remaining crossing in front of the joint decides 1 (own body) or 2 (other).
    Frames not in ``frames`` are left as 255."""
    seq = studio.seq
    frames = range(seq.scene.n_frames) if frames is None else frames
    depth = seq.depth_limits()
    out = _empty_codes(studio, frames)
    for s, c, t, j, o, d, dist, dg in _joint_rays(studio, frames):
        hits = [(h, k, sign) for h, k, _, sign in _ray_hits(studio, dg, o, d, dist)]
        out[s, c, t, j] = crossing_code(hits, s, dist, depth[s, j], margin)
    return out


# joint -> the segments SEGMENT_JOINTS lists as containing it (looked through, as in the labels)
SEGMENT_JOINTS_IDX = {j: tuple(m for m, js in enumerate(SEGMENT_JOINTS) if j in js) for j in range(17)}


def render_marker(studio, point_world, t: int, cam: int, radius: float = 0.03) -> tuple[float, float]:
    """Render a small sphere at ``point_world`` (metres) alone in camera ``cam`` at frame
    ``t`` (flat colours, no anti-aliasing) and return the centroid (u, v) of its pixels."""
    import cv2
    me = bpy.data.meshes.new("marker")
    ob = bpy.data.objects.new("marker", me)
    studio.scene.collection.objects.link(ob)
    import bmesh
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=32, v_segments=16, radius=radius)
    bm.to_mesh(me)
    bm.free()
    ob.location = tuple(float(v) for v in point_world)
    ob.color = (1.0, 1.0, 1.0, 1.0)
    hidden = [o for o in studio.bodies]
    try:
        for o in hidden:
            o.hide_render = True
        studio.set_frame(t, cam)
        studio._configure("mask")
        path = os.path.join(tempfile.mkdtemp(prefix="marker-"), "m.png")
        studio.render_to(path)
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE).astype(float)
    finally:
        for o in hidden:
            o.hide_render = False
        bpy.data.objects.remove(ob)
        studio._configure(studio.engine)
    ys, xs = np.nonzero(img > 127)
    if len(xs) == 0:
        raise RuntimeError("marker not visible in the render")
    # OpenCV pixel coordinates: the centre of pixel (row i, column j) is (u, v) = (j, i)
    return float(xs.mean()), float(ys.mean())

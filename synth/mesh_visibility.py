"""Visibility labels from rays cast against the skinned triangle meshes of every subject.

For each subject, camera, frame and H36M joint the code is (as :mod:`synth.visibility`)
``OUT_OF_FRAME`` (3) when behind the camera or outside the image, else the segment camera
centre -> joint is intersected with every triangle of every body:

* the joint lies inside its own closed surface (outward-facing triangles). Walking from
  the camera, each crossing of that surface is an entry (+1) or an exit (-1); the running
  sum is the winding number, >= 1 inside the body even where a strongly bent limb's skin
  overlaps itself (where plain crossing parity would say "outside"). The last entry from
  outside (winding 0 -> 1) is where the ray enters the body for good: it is the skin over
  the joint and does not block it when it lies within the joint's skin depth
  (``depth_limits``: a multiple of the radius of the body parts around the joint,
  :func:`joint_depth_limits`); farther away the ray has run through the body to reach the
  joint (a shoulder seen through the chest, all one closed surface) and the entry blocks.
  Own crossings after it are internal folds and never block; own crossings before it do.
  A joint outside its own surface (winding 0, a skinning artefact) is blocked by any;
* every other crossing at a distance ``< |joint - centre| - margin`` blocks; the nearest
  blocker decides ``SELF_OCCLUDED`` (1, own body) or ``OTHER_OCCLUDED`` (2); none: ``VISIBLE``.

The meshes move every frame (linear blend skinning), and rebuilding an acceleration
structure per frame costs more than the whole labels budget, so the ray casts are a
numba kernel that needs none: per camera and frame it projects the posed vertices onto
the camera's normalised image plane, bins the triangles whose 2D bounds reach a joint's
cell of a coarse grid, and runs an exact (float64 Moller-Trumbore) ray-triangle test only
against those. Since every ray starts at the camera centre, a triangle the ray passes
through always contains the joint's projection, so the culling loses nothing. The test
suite checks the kernel against embree ray casts on meshes rebuilt for each frame.
"""
from __future__ import annotations

import warnings

import numpy as np
from numba import njit, prange

from geometry.camera import camera_centre, project_points
from geometry.skeleton import N_JOINTS
from .body import SEGMENT_JOINTS
from .visibility import OUT_OF_FRAME, _in_frame

#: skin depth of a joint = this x the largest fitted capsule radius of the body parts it is in
DEPTH_FACTOR = 1.25
_GRID = 32          # cells per side of the culling grid over the joints' projections
_MAX_HITS = 64      # crossings kept per ray (a ray through two bodies crosses <= ~12)
DEFAULT_MARGIN_M = 0.01


@njit(parallel=True, cache=True)
def _skin_kernel(vb, idx, w, A, out):  # pragma: no cover - compiled
    T, V = out.shape[0], out.shape[1]
    K = idx.shape[1]
    for t in prange(T):
        for v in range(V):
            x, y, z = vb[v, 0], vb[v, 1], vb[v, 2]
            ox = oy = oz = 0.0
            for k in range(K):
                wk = w[v, k]
                if wk == 0.0:
                    continue
                M = A[t, idx[v, k]]
                ox += wk * (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3])
                oy += wk * (M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3])
                oz += wk * (M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3])
            out[t, v, 0] = ox
            out[t, v, 1] = oy
            out[t, v, 2] = oz


def sparse_weights(weights: np.ndarray):
    """Dense skinning weights (V, R) -> (idx (V, K) int64, w (V, K)) with K the largest
    number of joints any vertex depends on (unused slots have weight 0)."""
    W = np.asarray(weights, dtype=float)
    K = int(max(1, (W > 0).sum(1).max()))
    idx = np.argsort(-W, axis=1, kind="stable")[:, :K]
    return idx.astype(np.int64), np.take_along_axis(W, idx, 1)


def skin_vertices(vertices_bind, weights, skinning_matrices) -> np.ndarray:
    """Linear blend skinning: (V, 3) bind vertices, (V, R) weights and (T, R, 3, 4)
    ``M_j(t) M_j(bind)^-1`` -> (T, V, 3) posed vertices. Same result as
    :meth:`synth.human.HumanMesh.skin` (the numpy reference), ~10x faster."""
    idx, w = sparse_weights(weights)
    A = np.ascontiguousarray(skinning_matrices, dtype=np.float64)
    out = np.empty((A.shape[0], len(vertices_bind), 3))
    _skin_kernel(np.ascontiguousarray(vertices_bind, np.float64), idx, w, A, out)
    return out


@njit(parallel=True, cache=True)
def _cast_kernel(verts, faces, tri_owner, targets, target_owner, depth, O, R, tr, in_frame, margin,
                 codes):  # pragma: no cover - compiled
    C, F = O.shape[0], O.shape[1]
    N = targets.shape[1]
    V = verts.shape[1]
    NT = faces.shape[0]
    G = _GRID
    for cf in prange(C * F):
        c = cf // F
        f = cf % F
        if not in_frame[c, f].any():
            continue
        Rm = R[c, f]
        tv = tr[c, f]
        xn = np.empty(V)
        yn = np.empty(V)
        front = np.empty(V, np.bool_)
        for v in range(V):
            X = Rm[0, 0] * verts[f, v, 0] + Rm[0, 1] * verts[f, v, 1] + Rm[0, 2] * verts[f, v, 2] + tv[0]
            Y = Rm[1, 0] * verts[f, v, 0] + Rm[1, 1] * verts[f, v, 1] + Rm[1, 2] * verts[f, v, 2] + tv[1]
            Z = Rm[2, 0] * verts[f, v, 0] + Rm[2, 1] * verts[f, v, 1] + Rm[2, 2] * verts[f, v, 2] + tv[2]
            front[v] = Z > 1e-6
            if front[v]:
                xn[v] = X / Z
                yn[v] = Y / Z
            else:
                xn[v] = 0.0
                yn[v] = 0.0
        # joints' projections and the grid over them
        px = np.empty(N)
        py = np.empty(N)
        x0 = y0 = np.inf
        x1 = y1 = -np.inf
        for n in range(N):
            if not in_frame[c, f, n]:
                continue
            X = Rm[0, 0] * targets[f, n, 0] + Rm[0, 1] * targets[f, n, 1] + Rm[0, 2] * targets[f, n, 2] + tv[0]
            Y = Rm[1, 0] * targets[f, n, 0] + Rm[1, 1] * targets[f, n, 1] + Rm[1, 2] * targets[f, n, 2] + tv[1]
            Z = Rm[2, 0] * targets[f, n, 0] + Rm[2, 1] * targets[f, n, 1] + Rm[2, 2] * targets[f, n, 2] + tv[2]
            px[n] = X / Z
            py[n] = Y / Z
            x0 = min(x0, px[n])
            x1 = max(x1, px[n])
            y0 = min(y0, py[n])
            y1 = max(y1, py[n])
        pad = 1e-6 + 1e-3 * max(x1 - x0, y1 - y0)
        x0 -= pad
        y0 -= pad
        x1 += pad
        y1 += pad
        cw = (x1 - x0) / G
        ch = (y1 - y0) / G
        cell = np.full(N, -1, np.int64)
        marked = np.zeros(G * G, np.bool_)
        for n in range(N):
            if in_frame[c, f, n]:
                i = min(G - 1, int((px[n] - x0) / cw))
                j = min(G - 1, int((py[n] - y0) / ch))
                cell[n] = j * G + i
                marked[j * G + i] = True
        # bin triangles into the marked cells (CSR: count, then fill)
        start = np.zeros(G * G + 1, np.int64)
        n_behind = 0
        for pass_ in range(2):
            if pass_ == 1:
                for k in range(G * G):
                    start[k + 1] += start[k]
                fill = start[:-1].copy()
                items = np.empty(start[G * G], np.int64)
                behind = np.empty(n_behind, np.int64)
                n_behind = 0
            for tri in range(NT):
                a, b, d = faces[tri, 0], faces[tri, 1], faces[tri, 2]
                if not (front[a] and front[b] and front[d]):
                    if pass_ == 1:
                        behind[n_behind] = tri
                    n_behind += 1
                    continue
                bx0 = min(xn[a], min(xn[b], xn[d]))
                bx1 = max(xn[a], max(xn[b], xn[d]))
                by0 = min(yn[a], min(yn[b], yn[d]))
                by1 = max(yn[a], max(yn[b], yn[d]))
                if bx1 < x0 or bx0 > x1 or by1 < y0 or by0 > y1:
                    continue
                i0 = max(0, int((bx0 - x0) / cw))
                i1 = min(G - 1, int((bx1 - x0) / cw))
                j0 = max(0, int((by0 - y0) / ch))
                j1 = min(G - 1, int((by1 - y0) / ch))
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        k = j * G + i
                        if marked[k]:
                            if pass_ == 0:
                                start[k + 1] += 1
                            else:
                                items[fill[k]] = tri
                                fill[k] += 1
        # one ray per joint
        o = O[c, f]
        hit_t = np.empty(_MAX_HITS)
        hit_own = np.empty(_MAX_HITS, np.bool_)
        hit_sign = np.empty(_MAX_HITS, np.int64)
        for n in range(N):
            if not in_frame[c, f, n]:
                continue
            dx = targets[f, n, 0] - o[0]
            dy = targets[f, n, 1] - o[1]
            dz = targets[f, n, 2] - o[2]
            L = np.sqrt(dx * dx + dy * dy + dz * dz)
            dx /= L
            dy /= L
            dz /= L
            nh = 0
            k = cell[n]
            m_cell = start[k + 1] - start[k]
            for q in range(m_cell + n_behind):
                tri = items[start[k] + q] if q < m_cell else behind[q - m_cell]
                a, b, d = faces[tri, 0], faces[tri, 1], faces[tri, 2]
                v0x, v0y, v0z = verts[f, a, 0], verts[f, a, 1], verts[f, a, 2]
                e1x, e1y, e1z = verts[f, b, 0] - v0x, verts[f, b, 1] - v0y, verts[f, b, 2] - v0z
                e2x, e2y, e2z = verts[f, d, 0] - v0x, verts[f, d, 1] - v0y, verts[f, d, 2] - v0z
                pvx = dy * e2z - dz * e2y
                pvy = dz * e2x - dx * e2z
                pvz = dx * e2y - dy * e2x
                det = e1x * pvx + e1y * pvy + e1z * pvz
                if abs(det) < 1e-15:
                    continue
                inv = 1.0 / det
                tx, ty, tz = o[0] - v0x, o[1] - v0y, o[2] - v0z
                u = (tx * pvx + ty * pvy + tz * pvz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                qx = ty * e1z - tz * e1y
                qy = tz * e1x - tx * e1z
                qz = tx * e1y - ty * e1x
                w = (dx * qx + dy * qy + dz * qz) * inv
                if w < 0.0 or u + w > 1.0:
                    continue
                tt = (e2x * qx + e2y * qy + e2z * qz) * inv
                if tt <= 1e-9 or tt >= L:
                    continue
                if nh < _MAX_HITS:
                    hit_t[nh] = tt
                    hit_own[nh] = tri_owner[tri] == target_owner[n]
                    hit_sign[nh] = 1 if det > 0.0 else -1   # det > 0: against the outward normal
                    nh += 1
            # own crossings in order along the ray: the winding number (entries +1, exits -1)
            # says whether the joint is inside its body, robustly where a bent limb's skin
            # overlaps itself; the final entry from outside is the skin over the joint
            order = np.argsort(hit_t[:nh])
            wind = 0
            entry_t = -1.0
            for q in range(nh):
                h = order[q]
                if hit_own[h]:
                    wind += hit_sign[h]
                    if hit_sign[h] > 0 and wind == 1:
                        entry_t = hit_t[h]
            inside = wind >= 1 and entry_t >= 0.0
            seen_through = inside and L - entry_t <= depth[n]
            best = np.inf
            code = 0
            for h in range(nh):
                if hit_t[h] >= L - margin:
                    continue
                if hit_own[h] and inside:
                    # crossings after the final entry are internal folds; the entry itself
                    # blocks only when the joint lies deeper than its skin depth
                    if hit_t[h] > entry_t or (hit_t[h] == entry_t and seen_through):
                        continue
                if hit_t[h] < best:
                    best = hit_t[h]
                    code = 1 if hit_own[h] else 2
            codes[c, f, n] = code


@njit(parallel=True, cache=True)
def _bbox_kernel(verts, vert_owner, n_subjects, K, R, tr, out):  # pragma: no cover - compiled
    C, F = R.shape[0], R.shape[1]
    V = verts.shape[1]
    for cf in prange(C * F):
        c = cf // F
        f = cf % F
        Rm = R[c, f]
        tv = tr[c, f]
        for s in range(n_subjects):
            out[s, c, f, 0] = np.inf
            out[s, c, f, 1] = np.inf
            out[s, c, f, 2] = -np.inf
            out[s, c, f, 3] = -np.inf
        for v in range(V):
            X = Rm[0, 0] * verts[f, v, 0] + Rm[0, 1] * verts[f, v, 1] + Rm[0, 2] * verts[f, v, 2] + tv[0]
            Y = Rm[1, 0] * verts[f, v, 0] + Rm[1, 1] * verts[f, v, 1] + Rm[1, 2] * verts[f, v, 2] + tv[1]
            Z = Rm[2, 0] * verts[f, v, 0] + Rm[2, 1] * verts[f, v, 1] + Rm[2, 2] * verts[f, v, 2] + tv[2]
            if Z <= 1e-3:
                continue
            u = K[c, f, 0, 0] * X / Z + K[c, f, 0, 1] * Y / Z + K[c, f, 0, 2]
            w = K[c, f, 1, 1] * Y / Z + K[c, f, 1, 2]
            s = vert_owner[v]
            out[s, c, f, 0] = min(out[s, c, f, 0], u)
            out[s, c, f, 1] = min(out[s, c, f, 1], w)
            out[s, c, f, 2] = max(out[s, c, f, 2], u)
            out[s, c, f, 3] = max(out[s, c, f, 3], w)


def crossing_code(hits, subject: int, dist: float, depth: float, margin: float = DEFAULT_MARGIN_M) -> int:
    """The labels' rule (the module docstring) for one ray, in plain Python: ``hits`` is
    every body-surface crossing between the camera and the joint as (distance from the
    camera, owner subject, +1 entering / -1 leaving); ``dist`` the joint's distance and
    ``depth`` its skin depth. Returns VISIBLE (0), SELF_OCCLUDED (1) or OTHER_OCCLUDED (2).
    The numba kernel applies the same rule inline; the cross-checks (Blender's ray casts,
    embree on rebuilt meshes) call this."""
    hits = sorted(h for h in hits if h[0] < dist)
    wind, entry = 0, None
    for t, k, sign in hits:
        if k == subject:
            wind += sign
            if sign > 0 and wind == 1:
                entry = t
    inside = wind >= 1 and entry is not None
    seen_through = inside and dist - entry <= depth
    for t, k, _ in hits:
        if t >= dist - margin:
            break
        if k == subject and inside and (t > entry or (t == entry and seen_through)):
            continue
        return 1 if k == subject else 2
    return 0


def joint_depth_limits(radii) -> np.ndarray:
    """(17,) metres: how deep under its own skin a joint may lie and still be seen through
    it, ``DEPTH_FACTOR`` x the largest radius (M,) of the capsule segments that contain the
    joint (synth.body.SEGMENT_JOINTS; the capsules fitted to a realistic body)."""
    r = np.asarray(radii, dtype=float)
    out = np.zeros(N_JOINTS)
    for m, joints in enumerate(SEGMENT_JOINTS):
        for j in joints:
            out[j] = max(out[j], r[m])
    return DEPTH_FACTOR * out


def compute_mesh_visibility(joints3d, vertices, faces, K, R, t, dist, image_size, *, depth_limits,
                            margin: float = DEFAULT_MARGIN_M, chunk: int = 50, with_bbox: bool = False):
    """Visibility code of every joint of every subject in every camera and frame (and, with
    ``with_bbox``, each body's pixel box: the bounds of its projected vertices).

    Args:
        joints3d: (S, T, 17, 3) world metres, H36M order.
        vertices: list of S callables or arrays: subject s's posed vertices (T, V_s, 3)
            world metres, or a callable ``(t0, t1) -> (t1 - t0, V_s, 3)`` (skins on demand,
            so only ``chunk`` frames are in memory).
        faces: list of S (F_s, 3) int triangles (closed surfaces).
        K, R, t: (C, T, 3, 3), (C, T, 3, 3), (C, T, 3) per-frame cameras (OpenCV).
        dist: (C, 5) OpenCV distortion (k1, k2, p1, p2, k3) (only decides out-of-frame).
        image_size: (width, height) pixels.
        depth_limits: (S, 17) metres, each joint's skin depth (:func:`joint_depth_limits`).
        margin: metres; a crossing must lie this far in front of the joint to block it.

    Returns:
        (S, C, T, 17) uint8: VISIBLE, SELF_OCCLUDED, OTHER_OCCLUDED or OUT_OF_FRAME; with
        ``with_bbox`` also (S, C, T, 4) xyxy pixels clipped to the image, NaN where no
        vertex is in view (projected through the lens distortion when there is one).
    """
    J = np.asarray(joints3d, dtype=float)
    if J.ndim != 4 or J.shape[2:] != (N_JOINTS, 3):
        raise ValueError(f"joints3d: expected (S, T, 17, 3), got {J.shape}")
    S, T = J.shape[:2]
    if len(vertices) != S or len(faces) != S:
        raise ValueError(f"vertices, faces: expected one per subject ({S}), got {len(vertices)}, {len(faces)}")
    K, R, t = (np.asarray(x, dtype=float) for x in (K, R, t))
    C = K.shape[0]
    if K.shape != (C, T, 3, 3) or R.shape != (C, T, 3, 3) or t.shape != (C, T, 3):
        raise ValueError(f"cameras: expected K, R (C, T={T}, 3, 3) and t (C, T, 3), got {K.shape}, {R.shape}, {t.shape}")
    dist = np.zeros((C, 5)) if dist is None else np.asarray(dist, dtype=float)
    width, height = float(image_size[0]), float(image_size[1])
    N = S * N_JOINTS
    P = J.transpose(1, 0, 2, 3).reshape(T, N, 3)
    in_frame = _in_frame(P, K, R, t, dist, width, height)       # (C, T, N)
    sizes = []
    tris, owner = [], []
    base = 0
    for s in range(S):
        fs = np.asarray(faces[s], dtype=np.int64)
        nv = int(fs.max()) + 1
        tris.append(fs + base)
        owner.append(np.full(len(fs), s, np.int64))
        sizes.append(nv)
        base += nv
    tris = np.ascontiguousarray(np.concatenate(tris))
    owner = np.concatenate(owner)
    target_owner = np.repeat(np.arange(S), N_JOINTS).astype(np.int64)
    depth = np.asarray(depth_limits, dtype=float)
    if depth.shape != (S, N_JOINTS):
        raise ValueError(f"depth_limits: expected ({S}, {N_JOINTS}), got {depth.shape}")
    depth = np.ascontiguousarray(depth.reshape(-1))
    O = camera_centre(R, t)                                      # (C, T, 3)
    codes = np.full((C, T, N), OUT_OF_FRAME, np.uint8)
    vert_owner = np.repeat(np.arange(S), sizes).astype(np.int64)
    bbox = np.full((S, C, T, 4), np.nan)
    for t0 in range(0, T, chunk):
        t1 = min(T, t0 + chunk)
        vs = [v(t0, t1) if callable(v) else np.asarray(v)[t0:t1] for v in vertices]
        for s, v in enumerate(vs):
            if v.shape != (t1 - t0, sizes[s], 3):
                raise ValueError(f"vertices[{s}]: expected ({t1 - t0}, {sizes[s]}, 3) for frames {t0}:{t1}, "
                                 f"got {v.shape}")
        verts = np.ascontiguousarray(np.concatenate(vs, axis=1), dtype=np.float64)
        out = np.full((C, t1 - t0, N), OUT_OF_FRAME, np.uint8)
        _cast_kernel(verts, tris, owner, np.ascontiguousarray(P[t0:t1]), target_owner, depth,
                     np.ascontiguousarray(O[:, t0:t1]), np.ascontiguousarray(R[:, t0:t1]),
                     np.ascontiguousarray(t[:, t0:t1]), np.ascontiguousarray(in_frame[:, t0:t1]),
                     float(margin), out)
        codes[:, t0:t1] = out
        if with_bbox:
            f = slice(t0, t1)
            if np.any(dist):
                for s, v in enumerate(vs):
                    bbox[s, :, f] = _bbox_projected(v, K[:, f], R[:, f], t[:, f], dist)
            else:
                box = np.empty((S, C, t1 - t0, 4))
                _bbox_kernel(verts, vert_owner, S, np.ascontiguousarray(K[:, f]), np.ascontiguousarray(R[:, f]),
                             np.ascontiguousarray(t[:, f]), box)
                bbox[:, :, f] = box
    codes = codes.reshape(C, T, S, N_JOINTS).transpose(2, 0, 1, 3).copy()
    if not with_bbox:
        return codes
    return codes, _clip_boxes(bbox, width, height)


def _bbox_projected(v, K, R, t, dist) -> np.ndarray:
    """(C, F, 4) bounds of vertices (F, V, 3) projected with lens distortion (numpy)."""
    uv, depth = project_points(v, K, R, t, dist[:, None, :])   # (C, F, V, 2)
    ok = (depth > 1e-3) & np.isfinite(uv).all(-1)
    u = np.where(ok, uv[..., 0], np.nan)
    w = np.where(ok, uv[..., 1], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: no vertex in front
        return np.stack([np.nanmin(u, -1), np.nanmin(w, -1), np.nanmax(u, -1), np.nanmax(w, -1)], -1)


def _clip_boxes(box, width, height) -> np.ndarray:
    box = np.stack([np.clip(box[..., 0], 0, width), np.clip(box[..., 1], 0, height),
                    np.clip(box[..., 2], 0, width), np.clip(box[..., 3], 0, height)], -1)
    empty = ~((box[..., 2] > box[..., 0]) & (box[..., 3] > box[..., 1]) & np.isfinite(box).all(-1))
    box[empty] = np.nan
    return box

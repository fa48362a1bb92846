"""Per-joint visibility labels: ray-cast every joint against every subject's capsules.

For each subject, camera, frame and H36M joint the label is one of

* ``OUT_OF_FRAME`` (3): behind the camera, or projecting outside ``[0, w) x [0, h)``;
* otherwise the segment camera centre -> joint is tested against the capsules of all
  subjects (:func:`synth.body.body_capsules`). The nearest capsule whose solid the ray
  enters at distance ``< |joint - centre| - margin`` blocks the joint:
  ``SELF_OCCLUDED`` (1) if it belongs to the joint's own body, ``OTHER_OCCLUDED`` (2) if
  to another subject's, ``VISIBLE`` (0) if none does.

A joint is never blocked by the capsules of its own body that contain it: the segments
listed in :data:`synth.body.SEGMENT_JOINTS`, plus any own capsule whose solid contains
the joint in that frame (e.g. the pelvis joint lies inside the hip-to-hip "pelvis"
capsule, the thorax inside the clavicles, the neck inside "chest"; without this they
would be self-occluded from every direction). Capsules of *other* subjects that contain
the joint (contact, interpenetration) do block it.

Ray-capsule intersection is exact: the ray's interval inside the solid capsule is the
union of its intervals inside the finite cylinder (infinite cylinder clipped to the
slab between the end caps) and the two end spheres; ``a == b`` is a sphere.
"""
from __future__ import annotations

import numpy as np

from geometry.camera import camera_centre, project_points, world_to_cam
from geometry.skeleton import N_JOINTS
from synth.body import SEGMENT_JOINTS

VISIBLE, SELF_OCCLUDED, OTHER_OCCLUDED, OUT_OF_FRAME = 0, 1, 2, 3

#: a hit must lie this far (metres) in front of the joint to block it
DEFAULT_MARGIN_M = 0.01
#: float64 elements per (camera, frame, ray, capsule) work array in one chunk
_CHUNK_ELEMS = 1 << 16
_EPS = 1e-12

# (17, M) bool: capsule m is one of the segments joint j lies in
_OWN_SEGMENT = np.zeros((N_JOINTS, len(SEGMENT_JOINTS)), dtype=bool)
for _m, _js in enumerate(SEGMENT_JOINTS):
    _OWN_SEGMENT[list(_js), _m] = True


def _intervals_from_dots(du, do, ou, oo, length, radius):
    """Entry/exit distances of unit-direction rays through solid capsules.

    All arguments broadcast. With o = ray origin, d = unit direction, a/b the capsule ends,
    u = (b - a) / |b - a| (0 for a sphere), L = |b - a|:
    du = d.u, do = d.(o - a), ou = (o - a).u, oo = |o - a|^2, length = L, radius = r.
    Returns (t_in, t_out); a miss is (inf, -inf).
    """
    inf = np.inf
    r2 = radius * radius

    def sphere(bq, cq):  # |o + t d - c|^2 = r^2 with bq = d.(o-c), cq = |o-c|^2 - r^2
        disc = bq * bq - cq
        hit = disc >= 0.0
        sq = np.sqrt(np.where(hit, disc, 0.0))
        return np.where(hit, -bq - sq, inf), np.where(hit, -bq + sq, -inf)

    sa_in, sa_out = sphere(do, oo - r2)
    sb_in, sb_out = sphere(do - length * du, oo - 2.0 * length * ou + length * length - r2)

    # infinite cylinder about the axis: |perp(o - a) + t perp(d)|^2 = r^2
    A = np.maximum(1.0 - du * du, 0.0)
    Bh = do - du * ou
    Cc = oo - ou * ou - r2
    parallel = A < _EPS
    disc = Bh * Bh - A * Cc
    safe_A = np.where(parallel, 1.0, A)
    sq = np.sqrt(np.maximum(disc, 0.0))
    c_in = np.where(parallel, -inf, (-Bh - sq) / safe_A)
    c_out = np.where(parallel, inf, (-Bh + sq) / safe_A)
    c_hit = np.where(parallel, Cc <= 0.0, disc >= 0.0)
    # slab 0 <= ou + t du <= L between the end caps
    flat = np.abs(du) < _EPS
    safe_du = np.where(flat, 1.0, du)
    s0 = -ou / safe_du
    s1 = (length - ou) / safe_du
    lo = np.where(flat, -inf, np.minimum(s0, s1))
    hi = np.where(flat, inf, np.maximum(s0, s1))
    c_hit &= ~flat | ((ou >= 0.0) & (ou <= length))
    c_hit &= length > 0.0
    c_in = np.maximum(c_in, lo)
    c_out = np.minimum(c_out, hi)
    c_hit &= c_in <= c_out
    c_in = np.where(c_hit, c_in, inf)
    c_out = np.where(c_hit, c_out, -inf)

    # the capsule is convex, so the union of the three intervals is one interval
    t_in = np.minimum(np.minimum(sa_in, sb_in), c_in)
    t_out = np.maximum(np.maximum(sa_out, sb_out), c_out)
    return t_in, t_out


def _axis(a, b):
    ba = b - a
    length = np.linalg.norm(ba, axis=-1)
    u = ba / np.where(length > 0.0, length, 1.0)[..., None]
    return u, length


def ray_capsule_intervals(origins, directions, a, b, radius):
    """Where rays run inside solid capsules.

    Args:
        origins, directions: (..., 3) ray origins and (any non-zero length) directions.
        a, b: (..., 3) capsule segment ends (a == b: sphere); radius (...) metres.
            Everything broadcasts.

    Returns:
        (t_in, t_out) (...): distances along the *normalised* direction where the line
        enters and leaves the solid (t_in may be negative when the origin is inside or
        the capsule lies behind); (inf, -inf) where the line misses.
    """
    o = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if o.shape[-1:] != (3,) or d.shape[-1:] != (3,) or a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        raise ValueError(f"ray_capsule_intervals: origins {o.shape}, directions {d.shape}, "
                         f"a {a.shape}, b {b.shape} must all be (..., 3)")
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(n <= 0.0):
        raise ValueError("ray_capsule_intervals: zero-length direction")
    d = d / n
    u, length = _axis(a, b)
    oa = o - a
    return _intervals_from_dots(np.sum(d * u, -1), np.sum(d * oa, -1), np.sum(oa * u, -1),
                                np.sum(oa * oa, -1), length, np.asarray(radius, dtype=float))


def ray_capsule_first_hit(origins, directions, a, b, radius):
    """Distance (...) to the first surface crossing at t >= 0 (the exit when the origin
    is inside), inf on a miss. Same arguments as :func:`ray_capsule_intervals`."""
    t_in, t_out = ray_capsule_intervals(origins, directions, a, b, radius)
    return np.where(t_in >= 0.0, t_in, np.where(t_out >= 0.0, t_out, np.inf))


def _in_frame(joints, K, R, t, dist, width, height):
    """(C, T, N) bool: in front of the camera and projecting inside the image."""
    uv, z = project_points(joints, K, R, t, dist[:, None, :])
    u, v = uv[..., 0], uv[..., 1]
    ok = (z > 0.0) & (u >= 0.0) & (u < width) & (v >= 0.0) & (v < height)
    # OpenCV's radial polynomial folds back beyond its first turning point, so a point far
    # outside the field of view can land inside the image; refuse points past it.
    if np.any(dist[:, [0, 1, 4]]):
        Xc = world_to_cam(np.asarray(joints, float)[None], R, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = (Xc[..., 0] ** 2 + Xc[..., 1] ** 2) / (Xc[..., 2] ** 2)
        k1, k2, k3 = (dist[:, i, None, None] for i in (0, 1, 4))
        ok &= 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 ** 2 + 7.0 * k3 * r2 ** 3 > 0.0
    return ok


def compute_visibility(joints3d, capsules, K, R, t, dist, image_size, *,
                       margin=DEFAULT_MARGIN_M, chunk_elems=_CHUNK_ELEMS) -> np.ndarray:
    """Visibility code of every joint of every subject in every camera and frame.

    Args:
        joints3d: (S, T, 17, 3) world metres, H36M order.
        capsules: list of S tuples ``(a (T, M, 3), b (T, M, 3), radius (M,))`` from
            :func:`synth.body.body_capsules`, M = len(SEGMENT_NAMES).
        K, R, t: (C, T, 3, 3), (C, T, 3, 3), (C, T, 3) per-frame cameras (OpenCV).
        dist: (C, 5) OpenCV distortion (k1, k2, p1, p2, k3).
        image_size: (width, height) pixels.
        margin: metres; a capsule hit must be this far in front of the joint to block it.

    Returns:
        (S, C, T, 17) uint8: VISIBLE, SELF_OCCLUDED, OTHER_OCCLUDED or OUT_OF_FRAME.
    """
    J = np.asarray(joints3d, dtype=float)
    if J.ndim != 4 or J.shape[2:] != (N_JOINTS, 3):
        raise ValueError(f"joints3d: expected (S, T, 17, 3), got {J.shape}")
    if not np.all(np.isfinite(J)):
        raise ValueError("joints3d: contains non-finite values")
    S, T = J.shape[:2]
    K, R, t = (np.asarray(x, dtype=float) for x in (K, R, t))
    if K.ndim != 4 or K.shape[2:] != (3, 3) or K.shape[1] != T:
        raise ValueError(f"K: expected (C, T={T}, 3, 3), got {K.shape}")
    C = K.shape[0]
    if R.shape != (C, T, 3, 3):
        raise ValueError(f"R: expected (C={C}, T={T}, 3, 3), got {R.shape}")
    if t.shape != (C, T, 3):
        raise ValueError(f"t: expected (C={C}, T={T}, 3), got {t.shape}")
    dist = np.zeros((C, 5)) if dist is None else np.asarray(dist, dtype=float)
    if dist.shape != (C, 5):
        raise ValueError(f"dist: expected (C={C}, 5), got {dist.shape}")
    if len(image_size) != 2 or not all(float(s) > 0 for s in image_size):
        raise ValueError(f"image_size: expected (width, height) > 0, got {image_size}")
    width, height = float(image_size[0]), float(image_size[1])
    M = len(SEGMENT_JOINTS)
    if len(capsules) != S:
        raise ValueError(f"capsules: expected one (a, b, radius) per subject ({S}), got {len(capsules)}")
    A, B, RAD = [], [], []
    for s, cap in enumerate(capsules):
        if len(cap) != 3:
            raise ValueError(f"capsules[{s}]: expected a tuple (a, b, radius), got {len(cap)} items")
        a, b, r = (np.asarray(x, dtype=float) for x in cap)
        if a.shape != (T, M, 3) or b.shape != (T, M, 3) or r.shape != (M,):
            raise ValueError(f"capsules[{s}]: expected a, b (T={T}, M={M}, 3) and radius ({M},), "
                             f"got {a.shape}, {b.shape}, {r.shape}")
        if np.any(r <= 0.0):
            raise ValueError(f"capsules[{s}]: radii must be positive")
        A.append(a), B.append(b), RAD.append(r)
    A = np.concatenate(A, axis=1)          # (T, SM, 3)
    B = np.concatenate(B, axis=1)
    RAD = np.concatenate(RAD)              # (SM,)
    N, SM = S * N_JOINTS, S * M
    P = J.transpose(1, 0, 2, 3).reshape(T, N, 3)   # (T, N, 3) rays' end points

    codes = np.full((C, T, N), OUT_OF_FRAME, dtype=np.uint8)
    in_frame = _in_frame(P, K, R, t, dist, width, height)
    if not in_frame.any():
        return codes.reshape(C, T, S, N_JOINTS).transpose(2, 0, 1, 3).copy()

    ray_subj = np.repeat(np.arange(S), N_JOINTS)            # (N,)
    cap_subj = np.repeat(np.arange(S), M)                   # (SM,)
    same = ray_subj[:, None] == cap_subj[None, :]           # (N, SM)
    excl_static = same & np.tile(_OWN_SEGMENT, (S, S))      # (N, SM)
    U, L = _axis(A, B)                                      # (T, SM, 3), (T, SM)
    O = camera_centre(R, t)                                 # (C, T, 3)

    step = max(1, int(chunk_elems) // max(1, C * N * SM))
    for f0 in range(0, T, step):
        f = slice(f0, min(T, f0 + step))
        p, a, u, length = P[f], A[f], U[f], L[f]            # (F, N, 3), (F, SM, 3), (F, SM)
        # own capsules whose solid contains the joint: (F, N, SM)
        pa = p[:, :, None, :] - a[:, None, :, :]
        h = np.clip(np.einsum("fnmi,fmi->fnm", pa, u), 0.0, length[:, None, :])
        inside = np.sum((pa - h[..., None] * u[:, None]) ** 2, -1) < RAD ** 2
        excluded = excl_static | (same & inside)
        # rays camera -> joint: (C, F, N, 3)
        ray = p[None] - O[:, f, None, :]
        t_joint = np.linalg.norm(ray, axis=-1)
        d = ray / np.maximum(t_joint, _EPS)[..., None]
        oa = O[:, f, None, :] - a[None]                     # (C, F, SM, 3)
        du = d @ np.swapaxes(u, -1, -2)[None]               # (C, F, N, SM)
        do = d @ np.swapaxes(oa, -1, -2)
        ou = np.sum(oa * u[None], -1)[:, :, None, :]        # (C, F, 1, SM)
        oo = np.sum(oa * oa, -1)[:, :, None, :]
        t_in, t_out = _intervals_from_dots(du, do, ou, oo, length[None, :, None, :], RAD)
        hit = np.where(t_out >= 0.0, np.maximum(t_in, 0.0), np.inf)
        blocks = (hit < (t_joint - margin)[..., None]) & ~excluded[None]
        hit = np.where(blocks, hit, np.inf)
        first = np.argmin(hit, axis=-1)                     # (C, F, N)
        any_block = np.take_along_axis(blocks, first[..., None], -1)[..., 0]
        own = cap_subj[first] == ray_subj
        c = np.where(any_block, np.where(own, SELF_OCCLUDED, OTHER_OCCLUDED), VISIBLE)
        codes[:, f] = np.where(in_frame[:, f], c, OUT_OF_FRAME)
    return codes.reshape(C, T, S, N_JOINTS).transpose(2, 0, 1, 3).copy()

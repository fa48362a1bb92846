"""Geometric checks of realistic bodies (used by tests and benchmarks/human_bodies.py):
are the joints inside their own body, and do two bodies pass through each other?

"Inside" for a joint is the generalised winding number (the solid angle the closed surface
subtends, over 4 pi) >= 0.5: exact for a closed surface, and still right where a strongly
bent elbow's skin overlaps itself (ray parity would say "outside" there). Vertices inside
the other body use ray parity (trimesh, embree backend with ``embreex``) on meshes rebuilt
for each frame. They are checks, not part of label generation, so they may be slow and
are run on a subset of frames when long.
"""
from __future__ import annotations

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from .mesh_visibility import OUT_OF_FRAME, crossing_code
from .sequence import posed_vertices


def _contains(vertices, faces, points) -> np.ndarray:
    if len(points) == 0:
        return np.zeros(0, bool)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return mesh.contains(np.asarray(points, float))


def winding_number(vertices, faces, points) -> np.ndarray:
    """(P,) generalised winding number of points (P, 3) w.r.t. the triangle mesh (V, 3),
    (F, 3) with outward normals: 1 inside a closed surface, 0 outside (Van Oosterom and
    Strackee's solid angle of each triangle, summed)."""
    tri = np.asarray(vertices, float)[np.asarray(faces)]          # (F, 3, 3)
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, float)):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la \
            + np.einsum("ij,ij->i", c, a) * lb
        out[i] = np.sum(2.0 * np.arctan2(num, den)) / (4.0 * np.pi)
    return out


def joints_inside(posed_vertices, faces, joints3d) -> np.ndarray:
    """(T, J) bool: is each joint (T, J, 3) inside the body (T, V, 3) with triangles faces
    (winding number >= 0.5)?"""
    return np.stack([winding_number(v, faces, j) >= 0.5 for v, j in zip(posed_vertices, joints3d)])


def vertices_inside_other(verts_a, faces_a, verts_b, faces_b) -> np.ndarray:
    """(T,) number of body A's vertices inside body B plus B's inside A, frame by frame
    (bodies (T, V, 3)); only vertices inside the other body's bounding box are tested."""
    out = np.zeros(len(verts_a), np.int64)
    for t, (va, vb) in enumerate(zip(verts_a, verts_b)):
        for points, other, other_faces in ((va, vb, faces_b), (vb, va, faces_a)):
            lo, hi = other.min(0), other.max(0)
            cand = points[np.all((points >= lo) & (points <= hi), axis=1)]
            if len(cand):
                out[t] += int(_contains(other, other_faces, cand).sum())
    return out


def embree_visibility(seq, frames) -> dict:
    """An independent check of the mesh visibility labels of a realistic-body sequence:
    embree ray casts (trimesh, multiple hits) against both meshes rebuilt for each frame of
    ``frames``, entry/exit from the face normals, the labels' rule
    (:func:`synth.mesh_visibility.crossing_code`). Returns {(s, c, t, j): code} for the
    in-frame joint-views."""
    S, C, T, J = seq.visibility.shape
    O = seq.cameras.centres()
    depth = seq.depth_limits()
    faces = [b.mesh.faces for b in seq.scene.bodies]
    offsets = np.cumsum([0] + [b.mesh.n_vertices for b in seq.scene.bodies])
    owner = np.concatenate([np.full(len(f), s) for s, f in enumerate(faces)])
    out = {}
    for t in frames:
        verts = np.concatenate([posed_vertices(seq.scene, s, t, t + 1)[0] for s in range(S)])
        mesh = trimesh.Trimesh(verts, np.concatenate([f + offsets[s] for s, f in enumerate(faces)]), process=False)
        inter = RayMeshIntersector(mesh)
        for c in range(C):
            o = np.repeat(O[c, t][None], J, 0)
            for s in range(S):
                d = seq.joints3d_world[s, t] - o
                L = np.linalg.norm(d, axis=1)
                d /= L[:, None]
                loc, ray, tri = inter.intersects_location(o, d, multiple_hits=True)
                for j in range(J):
                    if seq.visibility[s, c, t, j] == OUT_OF_FRAME:
                        continue
                    m = ray == j
                    sign = np.where(mesh.face_normals[tri[m]] @ d[j] < 0, 1, -1)
                    hits = list(zip(np.linalg.norm(loc[m] - o[j], axis=1), owner[tri[m]], sign))
                    out[(s, c, t, j)] = crossing_code(hits, s, L[j], depth[s, j])
    return out

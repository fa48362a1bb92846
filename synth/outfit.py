"""Clothing painted onto a realistic body: which garment covers each face, and the UV
texture (skin, shirt or top, trousers or shorts, shoes, gloves, hair, eyes) the renderer
maps onto the mesh. Plain numpy + OpenCV; the Blender studio only loads the image.

Garment cuts are decided in our rig's rest pose, where every limb hangs straight down,
so "how far down the upper arm" is a height fraction between two joints.
"""
from __future__ import annotations

import cv2
import numpy as np

from geometry.skeleton import RIG_INDEX

from .human import PARTS, HumanMesh

#: garment labels, in the order of GARMENT_KEYS
GARMENTS = ("skin", "shirt", "trousers", "shoes", "hair", "gloves", "eyes")
SKIN, SHIRT, TROUSERS, SHOES, HAIR, GLOVES, EYES = range(len(GARMENTS))
_COLOUR_KEY = {SKIN: "skin_rgb", SHIRT: "shirt_rgb", TROUSERS: "trousers_rgb", SHOES: "shoes_rgb",
               HAIR: "hair_rgb", GLOVES: "glove_rgb"}
_EYE_RGB = (0.12, 0.09, 0.08)


def vertex_garments(mesh: HumanMesh, look: dict) -> np.ndarray:
    """(V,) garment label of every vertex (see GARMENTS) for an outfit ``look``
    (:func:`synth.human.sample_look`)."""
    rest = mesh.rest_vertices()
    z = rest[:, 2]
    J = mesh.joints_rest()                                              # (R, 3)
    jz = {n: J[RIG_INDEX[n], 2] for n in ("pelvis", "r_hip", "r_knee", "r_ankle", "r_shoulder", "r_elbow",
                                          "r_wrist", "thorax", "neck", "head")}
    dom = mesh.dominant_joint()
    side = lambda *names: np.isin(dom, [RIG_INDEX[f"{s}_{n}"] for s in ("r", "l") for n in names])  # noqa: E731
    is_ = lambda *names: np.isin(dom, [RIG_INDEX[n] for n in names])  # noqa: E731

    def frac(top, bottom):  # 0 at joint `top`, 1 at joint `bottom` (rest pose: straight down)
        return (jz[top] - z) / max(jz[top] - jz[bottom], 1e-6)

    g = np.full(mesh.n_vertices, SKIN, np.int8)
    # top: torso and (per cut) the arms
    torso = is_("pelvis_spine", "spine", "thorax_l", "thorax_r") | (is_("thorax") & (z < jz["thorax"] + 0.02))
    g[torso] = SHIRT
    upper, fore = side("shoulder"), side("elbow") & ~np.isin(mesh.part, [PARTS.index("hand.R"), PARTS.index("hand.L")])
    if look["sleeves"] == "short":
        g[upper & (frac("r_shoulder", "r_elbow") < 0.5)] = SHIRT
    elif look["sleeves"] == "long":
        g[upper] = SHIRT
        g[fore & (frac("r_elbow", "r_wrist") < 0.92)] = SHIRT
    elif look["sleeves"] == "none":  # sleeveless: the shoulder cap is bare too
        g[is_("thorax_l", "thorax_r") & (np.abs(rest[:, 0]) > 0.6 * np.abs(J[RIG_INDEX["r_shoulder"], 0]))] = SKIN
    # bottom
    g[is_("pelvis") | (is_("pelvis_spine") & (z < jz["pelvis"] + 0.07))] = TROUSERS
    thigh, shin = side("hip"), side("knee")
    if look["legs"] == "shorts":
        g[thigh & (frac("r_hip", "r_knee") < 0.6)] = TROUSERS
    else:
        g[thigh | (shin & (frac("r_knee", "r_ankle") < 0.97))] = TROUSERS
    # feet, hands
    g[side("ankle") & (z < jz["r_ankle"] + 0.035)] = SHOES
    hands = np.isin(mesh.part, [PARTS.index("hand.R"), PARTS.index("hand.L")])
    if look.get("gloves"):
        g[hands | (fore & (frac("r_elbow", "r_wrist") > 0.85))] = GLOVES
    # hair: above the hairline on the head, lower at the back than over the face
    head = is_("neck") & (z > jz["neck"])
    top = z.max()
    h_head = top - jz["neck"]
    front = rest[:, 1] > J[RIG_INDEX["head"], 1] + 0.02
    if look.get("hair") != "shaved":
        back_line = jz["neck"] + (0.05 if look.get("hair") == "long" else 0.35) * h_head
        g[head & ~front & (z > back_line)] = HAIR
        g[head & front & (z > top - 0.22 * h_head)] = HAIR
    g[np.isin(mesh.part, [PARTS.index("eye_cavity.L"), PARTS.index("eye_cavity.R")])] = EYES
    return g


def face_garments(mesh: HumanMesh, look: dict) -> np.ndarray:
    """(F,) garment of every triangle: the most common label of its three corners."""
    gv = vertex_garments(mesh, look)[mesh.faces]                       # (F, 3)
    counts = np.stack([(gv == k).sum(1) for k in range(len(GARMENTS))], 1)
    return np.argmax(counts, 1).astype(np.int8)


def _rasterize_labels(mesh: HumanMesh, vertex_labels: np.ndarray, size: int) -> np.ndarray:
    """(size, size) uint8 garment per texel (255 where no triangle covers it): inside each
    UV triangle the corners' one-hot labels are blended barycentrically and the largest
    wins, so a cut runs smoothly across triangles instead of along their edges."""
    px = np.empty_like(mesh.uv)
    px[..., 0] = mesh.uv[..., 0] * size - 0.5
    px[..., 1] = (1.0 - mesh.uv[..., 1]) * size - 0.5
    pids, depths, labels = [], [], []
    corner_labels = vertex_labels[mesh.faces]                           # (F, 3)
    lo = np.floor(px.min(1)).astype(int)
    hi = np.ceil(px.max(1)).astype(int)
    span = np.maximum(hi - lo + 1, 1)
    for w in np.unique(span[:, 0]):          # triangles grouped by box width and height:
        for h in np.unique(span[span[:, 0] == w, 1]):   # one vectorised pass per group
            sel = np.nonzero((span[:, 0] == w) & (span[:, 1] == h))[0]
            gx, gy = np.meshgrid(np.arange(w), np.arange(h))
            X = lo[sel, 0, None] + gx.ravel()[None]                     # (n, w*h)
            Y = lo[sel, 1, None] + gy.ravel()[None]
            a, b, c = px[sel, 0], px[sel, 1], px[sel, 2]
            det = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)[:, None]
            l0 = ((b[:, 1, None] - c[:, 1, None]) * (X - c[:, 0, None]) + (c[:, 0, None] - b[:, 0, None]) * (Y - c[:, 1, None])) / det
            l1 = ((c[:, 1, None] - a[:, 1, None]) * (X - c[:, 0, None]) + (a[:, 0, None] - c[:, 0, None]) * (Y - c[:, 1, None])) / det
            l2 = 1.0 - l0 - l1
            ok = (l0 >= -0.02) & (l1 >= -0.02) & (l2 >= -0.02) & (X >= 0) & (X < size) & (Y >= 0) & (Y < size)
            lab = corner_labels[sel]                                    # (n, 3)
            score = np.stack([l0 * (lab[:, 0, None] == k) + l1 * (lab[:, 1, None] == k) + l2 * (lab[:, 2, None] == k)
                              for k in range(len(GARMENTS))], -1)        # (n, w*h, G)
            k_best = np.argmax(score, -1)
            pids.append((Y * size + X)[ok])
            depths.append(np.minimum(np.minimum(l0, l1), l2)[ok])     # deeper inside wins at shared edges
            labels.append(k_best[ok])
    pid, depth, label = (np.concatenate(x) for x in (pids, depths, labels))
    order = np.lexsort((depth, pid))                                    # by texel, then depth
    last = np.r_[pid[order][1:] != pid[order][:-1], True]               # the deepest per texel
    out = np.full(size * size, 255, np.uint8)
    out[pid[order][last]] = label[order][last]
    return out.reshape(size, size)


def paint_texture(mesh: HumanMesh, look: dict, size: int = 1024) -> np.ndarray:
    """(size, size, 3) uint8 RGB texture in the mesh's UV layout: each texel takes the
    garment blended from its triangle's corners (:func:`vertex_garments`), coloured and
    modulated by seeded fabric noise (weave for tops, twill for trousers, strands for
    hair, mottling for skin). Image row 0 is v = 1 (top)."""
    rng = np.random.default_rng(look.get("fabric_seed", 0))
    label_img = _rasterize_labels(mesh, vertex_garments(mesh, look), size)
    # grow every island a few pixels so texture filtering never reads the background at seams
    empty = label_img == 255
    grown = cv2.dilate(np.where(empty, 0, label_img + 1).astype(np.uint8), np.ones((3, 3), np.uint8), iterations=4)
    label_img = np.where(empty & (grown > 0), grown - 1, label_img)
    label_img[label_img == 255] = SKIN
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 1.2)
    coarse = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 12)
    coarse /= coarse.std() + 1e-6
    pattern = {
        SKIN: 0.03 * coarse + 0.015 * noise,
        SHIRT: 0.05 * np.sin(xx * 1.9) * np.sin(yy * 1.9) + 0.05 * noise + 0.04 * coarse,
        TROUSERS: 0.07 * np.sin((xx + yy) * 1.3) + 0.06 * noise + 0.05 * coarse,
        SHOES: 0.05 * noise + 0.03 * coarse,
        HAIR: 0.18 * np.sin(xx * 2.7 + 3 * coarse) + 0.06 * noise,
        GLOVES: 0.04 * noise + 0.06 * coarse,
        EYES: 0.0 * noise,
    }
    out = np.zeros((size, size, 3), np.float32)
    for k, key in _COLOUR_KEY.items():
        m = label_img == k
        if m.any():
            rgb = np.asarray(look[key], np.float32)
            out[m] = np.clip(rgb[None] * (1.0 + pattern[k][m][:, None]), 0, 1)
    out[label_img == EYES] = _EYE_RGB
    return (out * 255).round().astype(np.uint8)

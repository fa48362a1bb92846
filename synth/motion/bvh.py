"""BVH files: reading, forward kinematics in the file's frame, writing our rig.

Plain numpy. Three pieces:

* :func:`read_bvh` parses any standard BVH file (HIERARCHY / ROOT / JOINT / End Site /
  MOTION) into :class:`BvhData`, keeping the file's axes, units and channel orders;
  every problem raises :class:`BvhError` naming the file (and the line when parsing).
* :func:`bvh_global` is forward kinematics in the file's own frame and units.
* :func:`write_bvh` / :func:`read_rig_bvh` store a MotionClip as a BVH of our 20-joint rig
  (Y up, metres, Blender-importable) and read it back exactly.

Mapping a BVH figure from another source onto the FLEX rig is
:mod:`synth.motion.retarget`; foot contact labels are :mod:`synth.motion.contacts`.

Axes. BVH files are Y up. Our world is Z up. A file vector ``(x, y, z)`` becomes the world
vector ``(x, -z, y)`` (a proper rotation, :data:`BVH_TO_WORLD`). This is also what
Blender's BVH importer does with its defaults (forward -Z, up Y), so a file written by
:func:`write_bvh` imports into Blender at exactly our world coordinates.

Euler angles. A CHANNELS line lists rotation channels in the order the rotations are
*composed*: ``Zrotation Xrotation Yrotation`` means ``R = R_Z @ R_X @ R_Y`` (intrinsic
"ZXY"), parent-from-child. The order is read from each joint's CHANNELS line, never
assumed.

Position channels. On the root they give the root position. On any other joint they
*replace* the OFFSET (per axis: an axis without a position channel keeps the OFFSET's
value), which is what some sources (and Blender's importer) do.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from geometry.kinematics import forward_kinematics
from geometry.rotations import euler_to_quat, quat_conj, quat_mul, quat_normalize, quat_to_matrix
from geometry.bvh_writer import _Q_B2W, BVH_TO_WORLD, write_rig_bvh
from geometry.skeleton import N_BONES, N_RIG, RIG_BONE, RIG_JOINTS, RIG_PARENTS, rig_rest_offsets
from synth.motion.clip import MotionClip
from synth.motion.contacts import detect_foot_contact, rig_ankles

__all__ = ["BvhError", "BvhData", "read_bvh", "bvh_global", "write_bvh", "read_rig_bvh", "BVH_TO_WORLD"]

_CHANNEL_NAMES = {f"{a}{k}".lower(): f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}


class BvhError(ValueError):
    """A BVH file is missing, malformed or does not fit; the message names the file."""


@dataclass
class BvhData:
    """A parsed BVH file, in the file's own axes and units.

    Attributes:
        names: (J,) joint names in file order (ROOT first; parents precede children).
        parents: (J,) parent index, -1 for a root.
        offsets: (J, 3) OFFSET of each joint from its parent, file units.
        channels: per joint, the channel names in file order, normalised to e.g.
            ``["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]``.
        motion: (F, C) float, one row per frame, C = total number of channels, columns in
            joint order then channel order; rotations in degrees.
        frame_time: seconds per frame as written in the file.
        end_sites: joint index -> (3,) End Site offset, file units.
        path: where it was read from ("" if built in memory); used in error messages.
    """

    names: list
    parents: list
    offsets: np.ndarray
    channels: list
    motion: np.ndarray
    frame_time: float
    end_sites: dict = field(default_factory=dict)
    path: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        """Frame rate from the Frame Time line (snapped to an integer within 10 ppm)."""
        return _fps_from_frame_time(self.frame_time)

    def children(self, j: int) -> list:
        return [i for i, p in enumerate(self.parents) if p == j]


def _fps_from_frame_time(ft: float) -> float:
    """1 / frame time, snapped to the nearest integer when within 10 ppm of it (files write
    0.00833333 for 120 fps and 0.0166667 for 60 fps)."""
    fps = 1.0 / float(ft)
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= 1e-5 * fps else fps


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------
class _Tokens:
    """Token stream over the HIERARCHY section: (token, 1-based line number)."""

    def __init__(self, toks, path, last_line):
        self.toks, self.i, self.path, self.last_line = toks, 0, path, last_line

    def error(self, msg, line=None):
        if line is None:
            line = self.toks[self.i][1] if self.i < len(self.toks) else self.last_line
        return BvhError(f"{self.path}: line {line}: {msg}")

    def peek(self):
        return self.toks[self.i][0] if self.i < len(self.toks) else None

    def line(self):
        return self.toks[self.i][1] if self.i < len(self.toks) else self.last_line

    def next(self, what):
        if self.i >= len(self.toks):
            raise self.error(f"unexpected end of HIERARCHY, expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, word):
        t, ln = self.next(repr(word))
        if t.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {t!r}", ln)
        return ln

    def floats(self, n, what):
        out = []
        for _ in range(n):
            t, ln = self.next(f"{n} numbers for {what}")
            try:
                out.append(float(t))
            except ValueError:
                raise self.error(f"{what}: expected a number, found {t!r}", ln) from None
        if not np.all(np.isfinite(out)):
            raise self.error(f"{what}: non-finite value {out}")
        return out

    def rest_of_line(self, ln):
        out = []
        while self.i < len(self.toks) and self.toks[self.i][1] == ln:
            out.append(self.toks[self.i][0])
            self.i += 1
        return out


def read_bvh(path) -> BvhData:
    """Parse a BVH file.

    Args:
        path: file path.

    Returns:
        :class:`BvhData` in the file's axes and units (rotation channels in degrees).

    Raises:
        BvhError: file missing/unreadable/empty, a syntax error (with its line number),
            a MOTION block with fewer numbers than ``Frames x channels`` or a non-number.
            Lines after the declared number of frames are ignored.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise BvhError(f"{p}: no such BVH file") from None
    except OSError as e:
        raise BvhError(f"{p}: cannot read BVH file ({e})") from None
    lines = text.splitlines()
    if not text.strip():
        raise BvhError(f"{p}: empty BVH file")

    toks, motion_line = [], None
    for i, line in enumerate(lines):
        parts = line.split()
        if parts and parts[0].upper() == "MOTION":
            motion_line = i
            break
        toks.extend((t, i + 1) for t in parts)
    ts = _Tokens(toks, p, len(lines))
    ts.expect("HIERARCHY")

    names, parents, offsets, channels, end_sites = [], [], [], [], {}

    def parse_joint(parent, kw_line):
        name = "_".join(ts.rest_of_line(kw_line))
        if not name:
            raise ts.error("joint without a name", kw_line)
        j = len(names)
        names.append(name)
        parents.append(parent)
        ts.expect("{")
        ts.expect("OFFSET")
        offsets.append(ts.floats(3, f"OFFSET of {name!r}"))
        chans = []
        if (ts.peek() or "").upper() == "CHANNELS":
            ln = ts.expect("CHANNELS")
            t, ln = ts.next("channel count")
            try:
                n = int(t)
            except ValueError:
                raise ts.error(f"CHANNELS of {name!r}: expected a count, found {t!r}", ln) from None
            listed = ts.rest_of_line(ln) if ts.line() == ln else []
            if len(listed) != n:
                raise ts.error(f"CHANNELS of {name!r} says {n} channels but lists {len(listed)}", ln)
            for c in listed:
                if c.lower() not in _CHANNEL_NAMES:
                    raise ts.error(f"CHANNELS of {name!r}: unknown channel {c!r}", ln)
                chans.append(_CHANNEL_NAMES[c.lower()])
        channels.append(chans)
        while True:
            t, ln = ts.next(f"JOINT, End Site or '}}' in {name!r}")
            u = t.upper()
            if u == "JOINT":
                parse_joint(j, ln)
            elif u == "END":
                ts.expect("Site")
                ts.rest_of_line(ln)  # some writers name the end site
                ts.expect("{")
                ts.expect("OFFSET")
                end_sites[j] = np.array(ts.floats(3, f"End Site OFFSET of {name!r}"))
                ts.expect("}")
            elif t == "}":
                return
            else:
                raise ts.error(f"unexpected {t!r} in joint {name!r}", ln)

    while ts.peek() is not None:
        t, ln = ts.next("ROOT")
        if t.upper() != "ROOT":
            raise ts.error(f"expected ROOT or MOTION, found {t!r}", ln)
        parse_joint(-1, ln)
    if not names:
        raise BvhError(f"{p}: no ROOT joint in HIERARCHY")
    if motion_line is None:
        raise BvhError(f"{p}: line {len(lines)}: no MOTION section")

    # MOTION header: "Frames: n" and "Frame Time: t" (tolerates "Frames:n")
    rest = [(i + 1, lines[i].split()) for i in range(motion_line + 1, len(lines))]
    rest = [(ln, parts) for ln, parts in rest if parts]

    def header(k, key):
        if k >= len(rest):
            raise BvhError(f"{p}: line {len(lines)}: MOTION block ends before {key!r}")
        ln, parts = rest[k]
        joined = " ".join(parts)
        if not joined.lower().startswith(key.lower()):
            raise BvhError(f"{p}: line {ln}: expected {key!r}, found {joined[:40]!r}")
        return ln, joined[len(key):].strip()

    ln, v = header(0, "Frames:")
    try:
        n_frames = int(v)
    except ValueError:
        raise BvhError(f"{p}: line {ln}: bad frame count {v!r}") from None
    if n_frames < 0:
        raise BvhError(f"{p}: line {ln}: negative frame count {n_frames}")
    ln, v = header(1, "Frame Time:")
    try:
        frame_time = float(v)
    except ValueError:
        raise BvhError(f"{p}: line {ln}: bad frame time {v!r}") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(f"{p}: line {ln}: frame time must be > 0, got {frame_time}")

    n_ch = sum(len(c) for c in channels)
    data = rest[2:2 + n_frames] if n_ch > 0 else []
    if n_ch > 0 and len(data) < n_frames:
        have = sum(len(parts) for _, parts in data)
        raise BvhError(
            f"{p}: line {len(lines)}: truncated MOTION block: header says {n_frames} frames x "
            f"{n_ch} channels = {n_frames * n_ch} numbers, file has {len(data)} frame lines "
            f"({have} numbers)")
    for k, (ln, parts) in enumerate(data):
        if len(parts) != n_ch:
            raise BvhError(f"{p}: line {ln}: frame {k} has {len(parts)} numbers, expected {n_ch} "
                           f"(one per channel); truncated or malformed MOTION block")
    try:
        motion = np.array([parts for _, parts in data], dtype=float).reshape(n_frames, n_ch)
    except ValueError:
        for ln, parts in data:
            for t in parts:
                try:
                    float(t)
                except ValueError:
                    raise BvhError(f"{p}: line {ln}: not a number: {t!r}") from None
        raise
    if not np.all(np.isfinite(motion)):
        bad = int(np.argwhere(~np.isfinite(motion))[0, 0])
        raise BvhError(f"{p}: line {data[bad][0]}: non-finite value in frame {bad}")
    return BvhData(names=names, parents=parents, offsets=np.array(offsets, dtype=float).reshape(-1, 3),
                   channels=channels, motion=motion, frame_time=frame_time, end_sites=end_sites,
                   path=str(p))


# --------------------------------------------------------------------------------------
# Forward kinematics in the file's frame
# --------------------------------------------------------------------------------------
def _axis_matrix(axis: str, deg: np.ndarray) -> np.ndarray:
    """Elementary rotation matrices (F, 3, 3) about 'X'/'Y'/'Z' by angles (F,) degrees."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = {
        "X": [[o, z, z], [z, c, -s], [z, s, c]],
        "Y": [[c, z, s], [z, o, z], [-s, z, c]],
        "Z": [[c, -s, z], [s, c, z], [z, z, o]],
    }[axis]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _rotation_from_channels(angles: np.ndarray, axes: str) -> np.ndarray:
    """Rotation channels (F, n) degrees in file order ``axes`` (e.g. "ZXY") -> (F, 3, 3),
    ``R = R_axes[0] @ R_axes[1] @ ...`` (intrinsic)."""
    F = angles.shape[0]
    if len(axes) == 0:
        return np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
    if sorted(axes) == ["X", "Y", "Z"]:
        return quat_to_matrix(euler_to_quat(angles, axes))
    R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
    for k, ax in enumerate(axes):
        R = R @ _axis_matrix(ax, angles[:, k])
    return R


def _local_transforms(bvh: BvhData):
    """Per joint: (translations (F, 3) file units, local rotations (F, 3, 3))."""
    F = bvh.n_frames
    col = 0
    out = []
    for j in range(bvh.n_joints):
        ch = bvh.channels[j]
        vals = bvh.motion[:, col:col + len(ch)]
        col += len(ch)
        t = np.repeat(np.asarray(bvh.offsets[j], float)[None], F, axis=0)
        rot_axes, rot_cols = "", []
        for k, c in enumerate(ch):
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] = vals[:, k]  # position channels REPLACE the offset
            else:
                rot_axes += c[0]
                rot_cols.append(k)
        out.append((t, _rotation_from_channels(vals[:, rot_cols], rot_axes)))
    return out


def bvh_global(bvh: BvhData):
    """Forward kinematics of a BVH figure in the file's own axes and units.

    Each joint: ``R_j = R_parent @ L_j`` and ``p_j = p_parent + R_parent @ t_j`` where
    ``L_j`` composes the joint's rotation channels in their listed order and ``t_j`` is
    its OFFSET with any position channels replacing the corresponding components (for
    the root, ``p = t``).

    Returns:
        positions (F, J, 3) file units and global rotation matrices (F, J, 3, 3).
    """
    F, J = bvh.n_frames, bvh.n_joints
    pos = np.zeros((F, J, 3))
    rot = np.zeros((F, J, 3, 3))
    for j, (t, L) in enumerate(_local_transforms(bvh)):
        p = bvh.parents[j]
        if p < 0:
            rot[:, j], pos[:, j] = L, t
        else:
            rot[:, j] = rot[:, p] @ L
            pos[:, j] = pos[:, p] + np.einsum("fab,fb->fa", rot[:, p], t)
    return pos, rot


# --------------------------------------------------------------------------------------
# Writing and reading our rig
# --------------------------------------------------------------------------------------
def write_bvh(path, clip: MotionClip) -> None:
    """Write a MotionClip as a BVH of the 20-joint FLEX rig (see
    :func:`geometry.bvh_writer.write_rig_bvh`; foot contact, name and meta are not stored)."""
    write_rig_bvh(path, clip.rotations, clip.root_pos, clip.bone_lengths, clip.fps)


def read_rig_bvh(path) -> MotionClip:
    """Read a BVH written by :func:`write_bvh` back into a MotionClip (the exact inverse:
    rotations to ~1e-10, root to ~1e-10 m, bone lengths from the OFFSET lengths, fps from
    Frame Time snapped to an integer within 10 ppm).

    Rotation channels may be in any order and the root's rotation may be anywhere in its
    CHANNELS line. Foot contact is not stored in BVH: it is recomputed with
    :func:`detect_foot_contact` (ankle within 3 cm of its local floor height and slow:
    runs below 0.5 m/s that come to rest below 0.25 m/s), the same rule
    :func:`synth.motion.retarget.retarget` uses.

    Raises:
        BvhError: the file is not a FLEX-rig BVH (joint names/parents, channels, or
            offsets not along the rig's rest directions).
    """
    bvh = read_bvh(path)
    where = bvh.path
    if list(bvh.names) != list(RIG_JOINTS) or list(bvh.parents) != list(RIG_PARENTS):
        raise BvhError(f"{where}: not a FLEX-rig BVH: joints {bvh.names[:5]}... do not match "
                       f"the rig's {N_RIG} joints {list(RIG_JOINTS[:5])}...")
    for j, ch in enumerate(bvh.channels):
        pos = [c for c in ch if c.endswith("position")]
        rots = [c for c in ch if c.endswith("rotation")]
        want_pos = 3 if j == 0 else 0
        if len(pos) != want_pos or sorted(c[0] for c in rots) != ["X", "Y", "Z"]:
            raise BvhError(f"{where}: joint {bvh.names[j]!r}: channels {ch} are not a rig BVH's "
                           f"({'3 positions and ' if j == 0 else ''}3 rotations)")
    C = BVH_TO_WORLD
    off_world = bvh.offsets @ C.T
    bl = np.zeros(N_BONES)
    for b in range(N_BONES):
        bl[b] = np.mean(np.linalg.norm(off_world[RIG_BONE == b], axis=-1))
    expect = rig_rest_offsets(bl)
    err = np.abs(off_world - expect).max()
    if err > 1e-6:
        raise BvhError(f"{where}: OFFSETs are not the rig's rest pose (max deviation {err:.3g} m)")

    T = bvh.n_frames
    q = np.zeros((T, N_RIG, 4))
    root = np.zeros((T, 3))
    col = 0
    for j, ch in enumerate(bvh.channels):
        vals = bvh.motion[:, col:col + len(ch)]
        col += len(ch)
        order = "".join(c[0] for c in ch if c.endswith("rotation"))
        ang = vals[:, [k for k, c in enumerate(ch) if c.endswith("rotation")]]
        q_file = euler_to_quat(ang, order) if T else np.zeros((0, 4))
        q[:, j] = quat_mul(quat_mul(_Q_B2W, q_file), quat_conj(_Q_B2W)) if T else q_file
        if j == 0:
            p = np.zeros((T, 3))
            for k, c in enumerate(ch):
                if c.endswith("position"):
                    p[:, "XYZ".index(c[0])] = vals[:, k]
            root = p @ C.T
    q = quat_normalize(q) if T else q
    fps = bvh.fps
    joints = forward_kinematics(q, bl, root) if T else np.zeros((0, N_RIG, 3))
    contact = detect_foot_contact(rig_ankles(joints), fps)
    return MotionClip(rotations=q, root_pos=root, bone_lengths=bl, foot_contact=contact, fps=fps,
                      name=Path(where).stem, meta={"source": where})

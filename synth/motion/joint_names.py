"""Which joint of a humanoid skeleton is which of the 17 H36M joints, from names and structure.

Plain Python, no fixed per-source table. Three steps:

1. **Names.** :func:`split_name` normalises a joint name: drops any ``namespace:`` and
   vendor prefix (``mixamorig``, ``Bip01``, ``joint_``, ...), splits camelCase and
   separators, reads the side from a ``L``/``Left``/``l``/``R``/``Right``/``r`` token at
   either end (``lThigh``, ``LeftUpLeg``, ``UpperArm_L``, ``Bip01_L_Calf``, ``hip.R``),
   and joins the rest into a lower-case base (``upleg``, ``forearm``). A base is matched
   against :data:`LIMB_SYNONYMS` (exact match; twist or roll bones do not match).
2. **Structure.** Per side, the (hip, knee, ankle) and (shoulder, elbow, wrist) chains
   are the best-ranked candidates that descend from one another. The pelvis is the
   deepest common ancestor of the two hips, the thorax that of the two shoulders (so
   Mixamo's ``Spine2``, CMU's ``chest`` and Bandai-Namco's ``Chest`` fall out without a
   name), the head a ``head`` below the thorax, the neck a ``neck`` between thorax and
   head (else the joint right above the head), and the spine a ``spine``/``abdomen`` on
   the path from pelvis to thorax (else the middle joint of that path).
3. **Geometry** is checked by :mod:`synth.motion.retarget`, which has the motion: left and
   right by the toes in the motion, limb lengths left vs right.

:func:`auto_joint_map` returns joint indices; :class:`JointMapError` names the H36M joints
it could not place and why.
"""
from __future__ import annotations

import re

from geometry.skeleton import H36M_JOINTS

__all__ = ["JointMapError", "LIMB_SYNONYMS", "SPINE_SYNONYMS", "split_name", "auto_joint_map"]


class JointMapError(ValueError):
    """No consistent map of a skeleton onto the 17 H36M joints; the message lists what is missing."""


#: limb role -> accepted base names (normalised, side removed), best first. "shoulder"
#: comes last for the upper arm because Mixamo and Bandai-Namco call the clavicle so.
LIMB_SYNONYMS: dict[str, tuple[str, ...]] = {
    "hip": ("upleg", "upperleg", "thigh", "femur", "uleg", "legupper", "hip"),
    "knee": ("leg", "lowerleg", "lowleg", "loleg", "leglower", "shin", "knee", "calf", "tibia", "shank",
             "crus"),
    "ankle": ("foot", "ankle"),
    "shoulder": ("upperarm", "uparm", "arm", "armupper", "shldr", "humerus", "shoulder"),
    "elbow": ("forearm", "lowerarm", "lowarm", "loarm", "armlower", "elbow", "radius"),
    "wrist": ("hand", "wrist"),
}
#: base names accepted for the H36M spine joint (between pelvis and thorax), best first
SPINE_SYNONYMS = ("spine", "abdomen", "lowerback", "spinelower", "waist", "belly", "torso", "back")
HEAD_SYNONYMS = ("head", "skull")
NECK_SYNONYMS = ("neck", "neckbase", "lowerneck")

#: leading tokens that carry no meaning (vendor / rig prefixes), dropped when more follow
_PREFIX_TOKENS = {"mixamorig", "bip", "bip01", "bip001", "joint", "jnt", "j", "b", "bn", "bone", "def", "sk",
                  "skel", "ik", "fk", "cc", "base", "rig", "character", "char", "armature", "ctrl"}
_SIDE_WORDS = {"l": "l", "left": "l", "lft": "l", "r": "r", "right": "r", "rt": "r", "rgt": "r"}
_ALL_BASES = {b for v in LIMB_SYNONYMS.values() for b in v} | set(SPINE_SYNONYMS) | set(HEAD_SYNONYMS) | set(
    NECK_SYNONYMS)


def _tokens(name: str) -> list[str]:
    name = re.split(r"[:|]", name)[-1]
    name = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", name)       # camelCase
    name = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", name)     # "LUpperArm" -> "L UpperArm"
    return [t for t in re.split(r"[^A-Za-z0-9]+", name.lower()) if t]


def split_name(name: str) -> tuple[str | None, str, str]:
    """Joint name -> (side "l" / "r" / None, base, digits), e.g. ``"mixamorig:LeftUpLeg"``
    -> ``("l", "upleg", "")``, ``"Spine2"`` -> ``(None, "spine", "2")``, ``"lhand"`` ->
    ``("l", "hand", "")`` (a glued one-letter side only when the rest is a known base)."""
    toks = _tokens(name)
    while len(toks) > 1 and (toks[0] in _PREFIX_TOKENS or toks[0].isdigit()):
        toks = toks[1:]
    side = None
    if len(toks) > 1 and toks[0] in _SIDE_WORDS:
        side, toks = _SIDE_WORDS[toks[0]], toks[1:]
    elif len(toks) > 1 and toks[-1] in _SIDE_WORDS:
        side, toks = _SIDE_WORDS[toks[-1]], toks[:-1]
    joined = "".join(toks)
    letters = re.sub(r"\d+", "", joined)
    digits = "".join(re.findall(r"\d+", joined))
    if side is None:
        for word, s in sorted(_SIDE_WORDS.items(), key=lambda kv: -len(kv[0])):
            for rest in (letters[len(word):] if letters.startswith(word) else None,
                         letters[:-len(word)] if letters.endswith(word) else None):
                if rest and rest in _ALL_BASES:
                    return s, rest, digits
    return side, letters, digits


def _ancestors(parents, j) -> list[int]:
    out = []
    p = parents[j]
    while p >= 0:
        out.append(p)
        p = parents[p]
    return out


def _depth(parents, j) -> int:
    return len(_ancestors(parents, j))


def _lca(parents, a, b) -> int:
    anc_a = [a] + _ancestors(parents, a)
    anc_b = set([b] + _ancestors(parents, b))
    for j in anc_a:
        if j in anc_b:
            return j
    return -1


def _path_between(parents, top, bottom) -> list[int]:
    """Joints strictly between ``top`` and its descendant ``bottom``, top-down."""
    out = []
    p = parents[bottom]
    while p >= 0 and p != top:
        out.append(p)
        p = parents[p]
    return out[::-1] if p == top else []


def _best_chain(parents, cands: dict, roles, side) -> tuple[list[int] | None, str]:
    """Best-ranked (a, b, c) candidates of three limb roles with a > b > c in ancestry."""
    lists = [cands.get((side, r), []) for r in roles]
    for r, lst in zip(roles, lists):
        if not lst:
            return None, f"{side}_{r}: no joint named like {'/'.join(LIMB_SYNONYMS[r][:4])}..."
    best, best_key = None, None
    for ra, a in lists[0]:
        for rb, b in lists[1]:
            if a not in _ancestors(parents, b):
                continue
            for rc, c in lists[2]:
                if b not in _ancestors(parents, c):
                    continue
                # rank by synonym order, then by the tightest chain (fewest joints in between)
                key = (ra + rb + rc, _depth(parents, c) - _depth(parents, a))
                if best_key is None or key < best_key:
                    best, best_key = [a, b, c], key
    if best is None:
        return None, f"{side} {'/'.join(roles)}: no candidates that descend from one another"
    return best, ""


def auto_joint_map(names, parents) -> dict[str, int]:
    """Map a skeleton onto the 17 H36M joints by names and structure (see module doc).

    Args:
        names: (J,) joint names.
        parents: (J,) parent index per joint, -1 for a root.

    Returns:
        H36M joint name -> joint index, all 17.

    Raises:
        JointMapError: lists every H36M joint that could not be placed, with the reason.
    """
    parents = list(parents)
    cands: dict[tuple, list] = {}
    centre: dict[str, list] = {"spine": [], "head": [], "neck": []}
    for j, n in enumerate(names):
        side, base, digits = split_name(n)
        if side is not None:
            for role, syn in LIMB_SYNONYMS.items():
                if base in syn:
                    cands.setdefault((side, role), []).append((syn.index(base), j))
        else:
            for role, syn in (("spine", SPINE_SYNONYMS), ("head", HEAD_SYNONYMS), ("neck", NECK_SYNONYMS)):
                if base in syn:
                    centre[role].append((syn.index(base), int(digits or 0), j))
    found, problems = {}, []
    for side in ("l", "r"):
        for roles in (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")):
            chain, why = _best_chain(parents, cands, roles, side)
            if chain is None:
                problems.append(why)
            else:
                found.update({f"{side}_{r}": j for r, j in zip(roles, chain)})
    for centre_joint, limb, plural in (("pelvis", "hip", "hips"), ("thorax", "shoulder", "shoulders")):
        left, right = found.get(f"l_{limb}"), found.get(f"r_{limb}")
        if left is None or right is None:
            continue
        j = _lca(parents, left, right)  # the deepest common parent of the two sides
        if j >= 0 and j not in (left, right):
            found[centre_joint] = j
        else:
            problems.append(f"{centre_joint}: the two {plural} have no common parent joint")
    if "thorax" in found:
        heads = sorted((r, _depth(parents, j), j) for r, _, j in centre["head"]
                       if found["thorax"] in _ancestors(parents, j))
        if heads:
            found["head"] = heads[0][2]
            between = _path_between(parents, found["thorax"], found["head"])
            necks = [j for _, _, j in sorted(centre["neck"]) if j in between]
            if necks:
                found["neck"] = min(necks, key=lambda j: _depth(parents, j))
            elif between:
                found["neck"] = between[-1]
            else:
                problems.append("neck: no joint between thorax and head")
        else:
            problems.append("head: no joint named head below the thorax")
    if "pelvis" in found and "thorax" in found:
        if found["pelvis"] not in _ancestors(parents, found["thorax"]):
            problems.append("spine: the thorax does not descend from the pelvis")
        else:
            between = _path_between(parents, found["pelvis"], found["thorax"])
            named = sorted((r, int(d or 0), _depth(parents, j), j) for r, d, j in centre["spine"] if j in between)
            if named:
                found["spine"] = named[0][3]
            elif between:
                found["spine"] = between[len(between) // 2]
            else:
                problems.append("spine: no joint between pelvis and thorax")
    missing = [h for h in H36M_JOINTS if h not in found]
    if missing:
        raise JointMapError(f"cannot place {', '.join(missing)} ({'; '.join(problems) or 'see names'})")
    dup = {}
    for h, j in found.items():
        dup.setdefault(j, []).append(h)
    shared = [f"{'/'.join(hs)}={names[j]}" for j, hs in dup.items() if len(hs) > 1]
    if shared:
        raise JointMapError(f"several H36M joints on one joint: {', '.join(shared)}")
    return {h: found[h] for h in H36M_JOINTS}

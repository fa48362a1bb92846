"""A user's own rigged character: the checks of its files and bone map (no Blender needed).

:func:`character_spec` is what ``synth.generate.RenderConfig`` runs on ``--character`` /
``--character-map`` before any work; :func:`resolve_bones` fits a checked map to one
imported armature's bone names (``synth.blender.character`` builds the scene).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from geometry.skeleton import H36M_JOINTS

from ..motion import retarget as _retarget

#: file extension -> importer
IMPORTERS = {".glb": "gltf", ".gltf": "gltf", ".fbx": "fbx"}
#: H36M joints a character may leave unmapped (rigs with fewer spine bones)
OPTIONAL_JOINTS = ("spine", "thorax")


@dataclass(frozen=True)
class CharacterSpec:
    """One character file for every subject, or one file per subject, plus a bone map.

    Attributes:
        paths: one path (every subject gets its own imported copy) or one per subject.
        map_name: "mixamo" (or another :data:`~synth.motion.retarget.JOINT_MAPS` key) or the
            JSON file's path.
        table: H36M joint name -> bone name ("|" separates alternatives; names match
            exactly, else case-insensitively ignoring any "namespace:" prefix).
    """

    paths: tuple
    map_name: str = "mixamo"
    table: dict = field(default_factory=dict)

    def path_for(self, k: int) -> Path:
        return Path(self.paths[min(k, len(self.paths) - 1)])


def load_bone_map(spec) -> tuple[str, dict]:
    """``spec``: None / a JOINT_MAPS key / a path to a JSON object {H36M joint: bone name}
    / a dict -> (name, table). Raises ValueError naming what is wrong."""
    if spec is None:
        spec = "mixamo"
    if isinstance(spec, dict):
        name, table = "custom", dict(spec)
    elif str(spec) in _retarget.JOINT_MAPS:
        return str(spec), dict(_retarget.JOINT_MAPS[str(spec)])
    else:
        p = Path(spec)
        if p.suffix.lower() != ".json":
            raise ValueError(f"unknown character bone map {str(spec)!r}; use one of: {', '.join(_retarget.JOINT_MAPS)}, "
                             "or a .json file mapping H36M joint names to bone names")
        if not p.is_file():
            raise ValueError(f"character bone map file not found: {p}")
        try:
            table = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{p}: not a readable JSON bone map ({e})") from None
        name = str(p)
    if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, str) and v.strip()
                                              for k, v in table.items()):
        raise ValueError(f"{name}: a bone map must be a JSON object of H36M joint name -> bone name (strings)")
    unknown = sorted(set(table) - set(H36M_JOINTS))
    if unknown:
        raise ValueError(f"{name}: unknown joint names {', '.join(unknown)}; "
                         f"H36M joints are {', '.join(H36M_JOINTS)}")
    absent = [h for h in H36M_JOINTS if h not in table and h not in OPTIONAL_JOINTS]
    if absent:
        raise ValueError(f"{name}: no bone given for {', '.join(absent)} (only {' and '.join(OPTIONAL_JOINTS)} "
                         "may be left out)")
    return name, table


def character_spec(paths, bone_map=None) -> CharacterSpec:
    """Check character file(s) and the bone map; ValueError (one line) when anything is wrong."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = tuple(Path(p) for p in paths)
    if not 1 <= len(paths) <= 2:
        raise ValueError("--character takes one file (used for both subjects) or two (one per subject), "
                         f"got {len(paths)}")
    for p in paths:
        if p.suffix.lower() not in IMPORTERS:
            raise ValueError(f"{p}: unsupported character file type {p.suffix or '(none)'!r}; "
                             f"use {', '.join(IMPORTERS)}")
        if not p.is_file():
            raise ValueError(f"character file not found: {p}")
    name, table = load_bone_map(bone_map)
    return CharacterSpec(paths=paths, map_name=name, table=table)


def as_character_spec(character) -> CharacterSpec:
    """A CharacterSpec, or one path / a list of paths (default "mixamo" bone map)."""
    if isinstance(character, CharacterSpec):
        return character
    return character_spec(character)


def resolve_bones(bone_names, table: dict, where: str = "") -> dict:
    """H36M joint -> bone name for the bones of one armature. ValueError lists what is
    missing; spine / thorax may be missing (or share a bone with each other)."""
    found, missing = _retarget._resolve(SimpleNamespace(names=list(bone_names)), table)
    required = [m for m in missing if m.split("=")[0].split(" ")[0] not in OPTIONAL_JOINTS]
    if required:
        raise ValueError(f"{where}: bone map does not fit this armature: missing {', '.join(required)} "
                         f"({len(bone_names)} bones, e.g. {', '.join(list(bone_names)[:6])})")
    if "spine" in found and "thorax" in found and found["spine"] == found["thorax"]:
        del found["spine"]
    by_bone = {}
    for h, i in found.items():
        by_bone.setdefault(i, []).append(h)
    shared = [f"{'/'.join(hs)}={bone_names[i]}" for i, hs in by_bone.items() if len(hs) > 1]
    if shared:
        raise ValueError(f"{where}: bone map puts several joints on one bone: {', '.join(shared)}")
    return {h: bone_names[found[h]] for h in H36M_JOINTS if h in found}

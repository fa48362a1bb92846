"""Low-level bpy helpers the studio and the user-character builder share: slotted-action
keying (Blender 4.4+), silencing Blender's own log lines, removing objects."""
from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

import bpy  # this package is the only place that imports bpy


def new_action(id_block, name: str, id_type: str):
    """A new action (one slot, one keyframe strip) assigned to ``id_block``; returns the
    strip's channelbag to key into."""
    act = bpy.data.actions.new(name)
    slot = act.slots.new(id_type=id_type, name=name)
    strip = act.layers.new("layer").strips.new(type="KEYFRAME")
    id_block.animation_data_create()
    id_block.animation_data.action = act
    id_block.animation_data.action_slot = slot
    return strip.channelbag(slot, ensure=True)


def key_values(channelbag, data_path: str, values: np.ndarray, group: str = ""):
    """Key ``values`` (T, D) on frames 0..T-1 with constant interpolation (exact at frames)."""
    values = np.asarray(values, float)
    if values.ndim == 1:
        values = values[:, None]
    T = values.shape[0]
    frames = np.arange(T, dtype=float)
    for i in range(values.shape[1]):
        fc = channelbag.fcurves.new(data_path, index=i, group_name=group)
        fc.keyframe_points.add(T)
        fc.keyframe_points.foreach_set("co", np.stack([frames, values[:, i]], 1).ravel())
        fc.keyframe_points.foreach_set("interpolation", np.zeros(T, dtype=np.int32))  # CONSTANT
        fc.update()


@contextlib.contextmanager
def quiet():
    """Silence Blender's per-render log lines ("Saved: ...", the software-GL start-up
    notice) at the file-descriptor level so the progress bar stays readable; Python-level
    errors from the render still propagate as exceptions."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        os.close(null)


def remove_objects(objs):
    """Delete ``objs`` from the blend data (unlinked from every collection)."""
    for o in objs:
        bpy.data.objects.remove(o, do_unlink=True)

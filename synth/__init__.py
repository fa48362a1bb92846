"""Synthetic multi-camera studio: motion library, bodies, cameras, visibility, writers.

Everything here is plain numpy; only ``synth/blender/`` imports ``bpy``."""

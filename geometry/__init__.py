"""Shared geometry: skeleton, rotations, forward kinematics, camera projection.

Plain numpy (and torch where marked generic); no Blender, no project-internal imports,
so `synth/`, `flex/` and `eval/` all depend on this package and never on each other's
internals."""

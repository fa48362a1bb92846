"""The Blender (bpy) side of the studio. The only package of this project that imports bpy."""

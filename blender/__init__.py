"""Adapters between Blender data and arrays: meshes, images, tangents, texel density, renders and bakes.

Reads go through `foreach_get` into numpy arrays and writes through `foreach_set` (no per-vertex Python). No
operators, no UI, no node-tree building beyond the temporary materials a bake or probe render needs. Imports
`bake/`, `compat` and `errors` only; importing this package does not import bpy (`blender.stdout` needs none).
"""

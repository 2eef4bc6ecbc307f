"""The tangent frame per texel of a mesh object, as Cycles' Normal Map node decodes with it (`bake.spaces`).

`cycles_texel_frames(obj, uv_map, shape, use_modifiers=True)` reads the mesh with `foreach_get` (the evaluated
mesh, modifiers included, as Cycles renders it and Blender's bake bakes it; or the base mesh), rasterizes its
render triangles in UV space at `shape` = (rows, cols) and interpolates per texel what the node interpolates:
MikkTSpace on the render triangles (`bake.spaces.render_tangents`) and the smooth normal, normalised where
`compat.normal_map_normalizes_interpolated_normal()` says Cycles does. Converting with these frames and decoding
with the node are exact inverses, in either direction.

`frames_key` is a content hash of everything the frames depend on (the arrays, the UV map, the version rule),
so a converted map can tell when it is stale.
"""

import hashlib
from contextlib import contextmanager

from .. import compat
from ..bake.spaces import rasterize_uv, render_tangents, texel_frames
from ..bake.tangents import TangentError
from ..errors import SetupError
from .mesh import loop_triangles
from .tangents import mesh_arrays, tangent_key


@contextmanager
def frame_mesh(obj, use_modifiers=True, depsgraph=None):
    """The mesh the frames are read from: `obj`'s evaluated mesh (a temporary, freed afterwards) or its base mesh."""
    if not use_modifiers:
        yield obj.data
        return
    import bpy

    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        yield mesh
    finally:
        evaluated.to_mesh_clear()


def _named(obj, error):
    return SetupError(f"object '{obj.name}': {error}")


def frames_of_mesh(mesh, uv_map, shape):
    """TexelFrames of a mesh datablock (see the module docstring); TangentError for a mesh MikkTSpace refuses."""
    arrays = mesh_arrays(mesh, uv_map)
    tris = loop_triangles(mesh)
    tangents, signs = render_tangents(arrays["positions"], arrays["corner_verts"], arrays["corner_normals"],
                                      arrays["corner_uvs"], tris)
    raster = rasterize_uv(arrays["positions"], arrays["corner_verts"], arrays["face_offsets"], arrays["corner_uvs"],
                          shape, corner_tris=tris)
    return texel_frames(raster, arrays["corner_normals"], tangents, signs,
                        unit_normal=compat.normal_map_normalizes_interpolated_normal())


def cycles_texel_frames(obj, uv_map, shape, use_modifiers=True, depsgraph=None):
    """(TexelFrames, key) of a mesh object at `shape`; SetupError naming the object for a mesh without the UV map,
    in edit mode, or that MikkTSpace refuses."""
    if obj is None or obj.type != 'MESH':
        raise SetupError(f"'{getattr(obj, 'name', obj)}' is not a mesh object")
    if obj.data.is_editmode:
        raise _named(obj, "the mesh is in edit mode; switch to object mode first")
    try:
        with frame_mesh(obj, use_modifiers, depsgraph) as mesh:
            return frames_of_mesh(mesh, uv_map, shape), _key(mesh, uv_map)
    except TangentError as error:
        raise _named(obj, error) from None


def _key(mesh, uv_map):
    rule = "unit" if compat.normal_map_normalizes_interpolated_normal() else "raw"
    return hashlib.sha256(f"{tangent_key(mesh, uv_map)} render-tangents {rule}".encode()).hexdigest()[:24]


def frames_key(obj, uv_map, use_modifiers=True, depsgraph=None):
    """What `cycles_texel_frames` would compute its frames from, as a hash (cheap: no MikkTSpace)."""
    try:
        with frame_mesh(obj, use_modifiers, depsgraph) as mesh:
            return _key(mesh, uv_map)
    except TangentError as error:
        raise _named(obj, error) from None

"""Compute and store MikkTSpace tangents on several mesh objects at once: the *Compute Tangents* service.

Every mesh is computed before any is written, so an error on one leaves all of them untouched; objects
sharing a mesh compute it once. Objects are looked up by name, so an ID made stale by a mode switch is not
used.
"""

from dataclasses import dataclass

import bpy

from ..bake.tangents import TangentError
from ..blender.tangents import named_error, tangents_for_mesh, write_tangent_attributes
from ..errors import SetupError


@dataclass
class TangentsWritten:
    meshes: int
    corners: int


def compute_tangents(object_names, uv_map=""):
    """Tangents for the meshes of the named objects, on `uv_map` (empty: each mesh's active render UV map).
    Returns TangentsWritten; SetupError naming the object and mesh (nothing written) when one fails."""
    results = {}
    for name in object_names:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != 'MESH':
            raise SetupError(f'"{name}" is not a mesh object')
        if obj.data.name in results:
            continue
        try:
            results[obj.data.name] = tangents_for_mesh(obj.data, uv_map)
        except TangentError as error:
            raise SetupError(str(named_error(obj, error))) from None
    for mesh_name, (tangents, signs) in results.items():
        write_tangent_attributes(bpy.data.meshes[mesh_name], tangents, signs)
    return TangentsWritten(len(results), sum(len(signs) for _, signs in results.values()))

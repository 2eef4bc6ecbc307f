"""MikkTSpace tangents of a mesh, read from Blender and stored back as corner attributes.

`bumplab_tangent` (FLOAT_VECTOR, CORNER) holds the object-space tangent, `bumplab_tangent_sign` (FLOAT, CORNER)
the bitangent sign; `shading/tangent_frame.py` decodes normal maps with them. Unlike `Mesh.calc_tangents()`
this handles n-gons (as their `loop_triangles`) and keeps the result in the file. `bumplab_tangent_key` on
the mesh says which arrays and UV map they were computed for (`tangents_current`). The operator and the
command line go through `setup.tangents`, which computes every mesh before writing any.
"""

import hashlib

import numpy as np

from ..bake.tangents import TangentError, mikktspace
from ..errors import UVMapError
from .mesh import resolve_uv_map

TANGENT_ATTRIBUTE = "bumplab_tangent"
SIGN_ATTRIBUTE = "bumplab_tangent_sign"
KEY_PROPERTY = "bumplab_tangent_key"  # on the mesh: hash of the arrays and UV map the tangents came from


def read_corner_normals(mesh) -> np.ndarray:
    """(L, 3) float32 corner normals. 4.1+ has `Mesh.corner_normals`; older versions fill `loops[].normal`."""
    out = np.empty(len(mesh.loops) * 3, np.float32)
    if hasattr(mesh, "corner_normals"):
        mesh.corner_normals.foreach_get("vector", out)
    else:
        mesh.calc_normals_split()
        mesh.loops.foreach_get("normal", out)
    return out.reshape(-1, 3)


def resolve_uv_layer(mesh, uv_map=""):
    """The named UV map, or the active render one when `uv_map` is empty (`mesh.resolve_uv_map`, the one rule).
    Raises TangentError if absent."""
    try:
        return mesh.uv_layers[resolve_uv_map(mesh, uv_map)]
    except UVMapError as error:
        raise TangentError(str(error)) from None


def _read_corner_verts(mesh) -> np.ndarray:
    """(L,) int32 vertex per corner. The `.corner_vert` attribute (4.0+) reads fast; `loops` is the fallback."""
    out = np.empty(len(mesh.loops), np.int32)
    attribute = mesh.attributes.get(".corner_vert")
    if attribute is not None:
        attribute.data.foreach_get("value", out)
    else:
        mesh.loops.foreach_get("vertex_index", out)
    return out


def mesh_arrays(mesh, uv_map=""):
    """The arrays `mikktspace` takes, read with foreach_get: a dict of positions, corner_verts, face_offsets,
    corner_normals, corner_uvs, corner_tris (None without n-gons)."""
    n_verts, n_corners, n_faces = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    layer = resolve_uv_layer(mesh, uv_map)

    # Generic attributes read as one memory copy; the MeshVertex/MeshUVLoop wrappers go element by element.
    positions = np.empty(n_verts * 3, np.float32)
    if n_verts:  # an empty mesh has no position attribute at all
        mesh.attributes["position"].data.foreach_get("vector", positions)
    face_offsets = np.empty(n_faces + 1, np.int32)
    mesh.polygons.foreach_get("loop_start", face_offsets[:-1])
    face_offsets[-1] = n_corners
    uvs = np.empty(n_corners * 2, np.float32)
    uv_attribute = mesh.attributes.get(layer.name)
    if uv_attribute is not None and uv_attribute.data_type == 'FLOAT2' and uv_attribute.domain == 'CORNER':
        uv_attribute.data.foreach_get("vector", uvs)
    else:
        layer.data.foreach_get("uv", uvs)
    corner_tris = None
    if n_faces and (np.diff(face_offsets) > 4).any():
        # Only n-gons need the renderer's tessellation.
        tris = np.empty(len(mesh.loop_triangles) * 3, np.int32)
        mesh.loop_triangles.foreach_get("loops", tris)
        corner_tris = tris.reshape(-1, 3)
    return {
        "positions": positions.reshape(-1, 3),
        "corner_verts": _read_corner_verts(mesh),
        "face_offsets": face_offsets,
        "corner_normals": read_corner_normals(mesh),
        "corner_uvs": uvs.reshape(-1, 2),
        "corner_tris": corner_tris,
    }


def tangent_key(mesh, uv_map=""):
    """A content hash of everything MikkTSpace reads (positions, topology, corner normals, UVs) and the UV map's
    name: reading the arrays costs a fraction of computing the tangents."""
    hasher = hashlib.sha256(resolve_uv_layer(mesh, uv_map).name.encode())
    for array in mesh_arrays(mesh, uv_map).values():
        if array is not None:
            hasher.update(np.ascontiguousarray(array).tobytes())
    return hasher.hexdigest()[:24]


def tangents_current(mesh, uv_map=""):
    """True when the mesh's tangent attributes were written for exactly its current arrays and UV map."""
    stored = mesh.get(KEY_PROPERTY)
    if stored is None or TANGENT_ATTRIBUTE not in mesh.attributes or SIGN_ATTRIBUTE not in mesh.attributes:
        return False
    return stored == tangent_key(mesh, uv_map)


def write_tangent_attributes(mesh, tangents, signs, key=None):
    """Replace `bumplab_tangent` and `bumplab_tangent_sign` on the mesh's corners; `key` (tangent_key) marks
    them current, else any previous mark goes."""
    attributes = mesh.attributes
    for name, data_type in ((TANGENT_ATTRIBUTE, 'FLOAT_VECTOR'), (SIGN_ATTRIBUTE, 'FLOAT')):
        old = attributes.get(name)
        if old is not None:
            attributes.remove(old)
        attributes.new(name, data_type, 'CORNER')
    # Look up again after adding: attribute references do not survive changes to the collection.
    attributes[TANGENT_ATTRIBUTE].data.foreach_set("vector", np.ascontiguousarray(tangents, np.float32).ravel())
    attributes[SIGN_ATTRIBUTE].data.foreach_set("value", np.ascontiguousarray(signs, np.float32))
    if key is not None:
        mesh[KEY_PROPERTY] = key
    elif KEY_PROPERTY in mesh:
        del mesh[KEY_PROPERTY]
    # Redraw and re-evaluate users; mesh.update() would also drop cached normals for nothing.
    mesh.update_tag()


def tangents_for_mesh(mesh, uv_map=""):
    """(tangents, signs) for a mesh datablock, without writing. Raises TangentError (no mesh name)."""
    if mesh.is_editmode:
        raise TangentError("mesh is in edit mode; switch to object mode first")
    return mikktspace(**mesh_arrays(mesh, uv_map))


def named_error(obj, error):
    """`error` (a TangentError about a mesh) as one naming the object and its mesh."""
    return TangentError(f'object "{obj.name}" (mesh "{obj.data.name}"): {error}')


def compute_tangents_for_object(obj, uv_map="") -> int:
    """Compute and store tangents on a mesh object's data; returns the number of corners written.

    The headless entry point (CLI, scripts). Raises TangentError naming the object and mesh; nothing is
    written then.
    """
    if obj is None or obj.type != 'MESH':
        raise TangentError(f'"{getattr(obj, "name", obj)}" is not a mesh object')
    try:
        tangents, signs = tangents_for_mesh(obj.data, uv_map)
    except TangentError as error:
        raise named_error(obj, error) from None
    write_tangent_attributes(obj.data, tangents, signs)
    return len(signs)

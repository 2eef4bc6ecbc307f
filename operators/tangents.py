"""Compute MikkTSpace tangents for meshes and store them as corner attributes.

`bumplab_tangent` (FLOAT_VECTOR, CORNER) holds the object-space tangent, `bumplab_tangent_sign` (FLOAT, CORNER)
the bitangent sign; `shading/tangent_frame.py` decodes normal maps with them. Unlike `Mesh.calc_tangents()`
this handles n-gons (as their `loop_triangles`) and keeps the result in the file.
"""

import hashlib

import bpy
import numpy as np

from ..bake.tangents import TangentError, mikktspace

TANGENT_ATTRIBUTE = "bumplab_tangent"
SIGN_ATTRIBUTE = "bumplab_tangent_sign"
KEY_PROPERTY = "bumplab_tangent_key"  # on the mesh: hash of the arrays and UV map the tangents came from
computed = {"meshes": 0}  # MikkTSpace runs in this process; planning reports it, tests count it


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
    """The named UV map, or the active render one when `uv_map` is empty. Raises TangentError if absent."""
    layers = mesh.uv_layers
    if uv_map:
        layer = layers.get(uv_map)
        if layer is None:
            raise TangentError(f'no UV map named "{uv_map}"')
        return layer
    for layer in layers:
        if layer.active_render:
            return layer
    if len(layers):
        return layers.active or layers[0]
    raise TangentError("no UV map: tangents need UV coordinates")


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
    computed["meshes"] += 1
    return mikktspace(**mesh_arrays(mesh, uv_map))


def _named(obj, error):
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
        raise _named(obj, error) from None
    write_tangent_attributes(obj.data, tangents, signs)
    return len(signs)


def _target_objects(context):
    """Selected mesh objects, else the active object if it is a mesh."""
    selected = [obj for obj in (getattr(context, "selected_objects", None) or ()) if obj.type == 'MESH']
    if selected:
        return selected
    active = getattr(context, "active_object", None)
    return [active] if active is not None and active.type == 'MESH' else []


class BUMPLAB_OT_compute_tangents(bpy.types.Operator):
    bl_idname = "bumplab.compute_tangents"
    bl_label = "Compute Tangents"
    bl_description = (
        "Store MikkTSpace tangents and bitangent signs as corner attributes "
        "(bumplab_tangent, bumplab_tangent_sign) on the selected meshes, n-gons included"
    )
    bl_options = {'REGISTER', 'UNDO'}

    uv_map: bpy.props.StringProperty(
        name="UV Map",
        description="UV map the tangents follow; empty uses each mesh's active render UV map",
        default="",
    )

    @classmethod
    def poll(cls, context):
        if not _target_objects(context):
            cls.poll_message_set("Select a mesh object")
            return False
        return True

    def execute(self, context):
        if context.mode != 'OBJECT':
            # Edit-mode meshes hold their data in BMesh; leaving edit mode writes it back first.
            bpy.ops.object.mode_set(mode='OBJECT')
        # Look objects up by name after the mode switch; compute everything before writing anything, so an
        # error on one mesh leaves all of them untouched.
        names = [obj.name for obj in _target_objects(context)]
        results = {}
        for name in names:
            obj = bpy.data.objects[name]
            if obj.data.name in results:
                continue
            try:
                results[obj.data.name] = tangents_for_mesh(obj.data, self.uv_map)
            except TangentError as error:
                self.report({'ERROR'}, str(_named(obj, error)))
                return {'CANCELLED'}
        for mesh_name, (tangents, signs) in results.items():
            write_tangent_attributes(bpy.data.meshes[mesh_name], tangents, signs)
        corners = sum(len(signs) for _, signs in results.values())
        self.report({'INFO'}, f"Tangents for {len(results)} mesh(es), {corners} corners")
        return {'FINISHED'}


classes = (BUMPLAB_OT_compute_tangents,)

"""A mesh object's geometry as arrays: the UV map to use, world-space triangles, edge lengths, object scale, a
check of its transform, and a content hash of what a setup depends on."""

import hashlib

import numpy as np

from ..errors import SetupError, UVMapError


def resolve_uv_map(mesh, uv_map=""):
    """The UV map's name: `uv_map` if given, else the active render UV map (else the active one, else the
    first). Raises UVMapError naming the mesh when it has none, or not `uv_map`."""
    layers = mesh.uv_layers
    if not len(layers):
        raise UVMapError(f"mesh '{mesh.name}' has no UV map")
    if uv_map:
        if uv_map not in layers:
            raise UVMapError(f"mesh '{mesh.name}' has no UV map '{uv_map}'")
        return uv_map
    render = next((layer for layer in layers if layer.active_render), None)
    return (render or layers.active or layers[0]).name


def loop_triangles(mesh):
    """(T, 3) int64 corner indices of the renderer's triangles (`loop_triangles`) of every face."""
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", tris)
    return tris.reshape(-1, 3)


def _positions(mesh):
    positions = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", positions)
    return positions.reshape(-1, 3)


def world_triangles(obj, uv_map):
    """(T, 3, 3) world-space corners and (T, 3, 2) UVs of the mesh's loop triangles."""
    mesh = obj.data
    tris = loop_triangles(mesh).ravel()
    corner_verts = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    world = _positions(mesh) @ matrix[:3, :3].T + matrix[:3, 3]
    uvs = np.empty(len(mesh.loops) * 2, dtype=np.float64)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uvs)
    return world[corner_verts[tris]].reshape(-1, 3, 3), uvs.reshape(-1, 2)[tris].reshape(-1, 3, 2)


def edges(mesh):
    """(E, 2) int64 vertex indices of the mesh's edges."""
    pairs = np.empty(len(mesh.edges) * 2, dtype=np.int64)
    mesh.edges.foreach_get("vertices", pairs)
    return pairs.reshape(-1, 2)


def mean_edge_length(positions, edge_pairs, matrix):
    """Mean length in metres of the edges (E, 2) of object-space `positions` (V, 3) under the 4x4 `matrix`
    (its translation does not matter); 0 without edges."""
    if not len(edge_pairs):
        return 0.0
    ends = (positions @ np.asarray(matrix, dtype=np.float64)[:3, :3].T)[edge_pairs]
    return float(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1).mean())


def object_mean_edge_length(obj):
    """`mean_edge_length` of a mesh object's own edges under its world matrix."""
    mesh = obj.data
    return mean_edge_length(_positions(mesh), edges(mesh), np.array(obj.matrix_world, dtype=np.float64))


def check_transform(obj):
    """SetupError when the object's world transform is not finite or has a scale of zero along an axis (its
    own scale or a parent's): then none of its faces has any area in the world. The caller names the object."""
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    if not np.isfinite(matrix).all():
        raise SetupError("the object has a NaN or infinite transform (location, rotation or scale)")
    scales = np.linalg.svd(matrix[:3, :3], compute_uv=False)
    if not scales.min() > 1e-12 * max(scales.max(), 1e-300):
        world_scale = tuple(round(v, 6) for v in obj.matrix_world.to_scale())
        raise SetupError(f"the object is scaled to zero along an axis (world scale {world_scale}, its own or a "
                         "parent's): its faces have no area")


def object_scale(obj):
    """A uniform stand-in for the object's scale, so a Displace modifier (object space) moves metres."""
    det = abs(np.linalg.det(np.array(obj.matrix_world, dtype=np.float64)[:3, :3]))
    return det ** (1.0 / 3.0) if det > 0.0 else 1.0


def content_hash(obj):
    """A hash of the object's positions, topology, every UV map (name and values) and world matrix: what
    texel size, Displace strength and the setups built from them depend on."""
    mesh = obj.data
    positions = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", positions)
    corners = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    hasher = hashlib.sha256(positions.tobytes())
    hasher.update(corners.tobytes())
    for layer in mesh.uv_layers:
        uvs = np.empty(len(mesh.loops) * 2, np.float32)
        layer.data.foreach_get("uv", uvs)
        hasher.update(layer.name.encode() + uvs.tobytes())
    hasher.update(np.array(obj.matrix_world, np.float64).tobytes())
    return hasher.hexdigest()[:24]

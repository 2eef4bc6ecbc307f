"""bake.spaces against Cycles: its tangent <-> object conversions match Cycles' own on a UV sphere, Suzanne and a
mirrored mesh.

Forward: a material decodes a tangent-space map with the Normal Map node (TANGENT) and Cycles bakes NORMAL in
OBJECT space; `tangent_to_object` must give the same normals. Reverse: the Normal Map node decodes an
object-space map (OBJECT) and Cycles bakes NORMAL in TANGENT space; `object_to_tangent` must give the same
tangent-space map. Both bakes sample texel centres (1 sample) and read the maps with Closest interpolation, so
every texel is compared at the same point.

Two things Cycles does that the comparison follows (measured at 128², see bake/spaces.py):
- the Normal Map node decodes with MikkTSpace computed on the render triangles (`render_tangents`), while
  Blender's tangent-space bake converts with `calc_tangents`' quad tangents (`mikktspace`);
- Cycles 5.3's Normal Map node normalises the interpolated normal (`unit_normal=True`); 4.5 and 5.0 and the
  bake do not.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab import compat  # noqa: E402
from bumplab.bake.images import decode_normals, encode_normals  # noqa: E402
from bumplab.bake.metrics import angle_between_deg  # noqa: E402
from bumplab.bake.normals import height_to_normal  # noqa: E402
from bumplab.bake.spaces import (object_to_tangent, rasterize_uv, render_tangents, tangent_to_object,  # noqa: E402
                                 texel_frames)
from bumplab.bake.tangents import mikktspace  # noqa: E402
from bumplab.blender.tangents import mesh_arrays  # noqa: E402

import tangent_corpus as corpus  # noqa: E402

SIZE = 128
# Blender's normal_compress writes n / 2 + 0.5 + 1e-5 (a bias so that flat maps round to 128 in 8 bits).
COMPRESS_BIAS = 1e-5
# Texels the bake leaves alone keep this colour; it decodes to a vector of length sqrt(3), no unit normal.
UNBAKED = (0.0, 0.0, 0.0)
# Cycles' Normal Map node normalises the interpolated normal from 5.3 on (5.0 does not; versions between are
# untested).
NORMAL_MAP_UNIT_NORMAL = bpy.app.version >= (5, 3, 0)


def mirrored_islands():
    """Half a UV sphere mirrored in x (left-handed UVs on the mirrored half), the halves' UVs moved apart so
    both islands are in the map: u of the original half in [0, 0.48], of the mirrored half in [0.52, 1]."""
    obj = corpus.mirrored_shared_uvs()
    arrays = mesh_arrays(obj.data)
    positions, corner_verts, offsets = arrays["positions"], arrays["corner_verts"], arrays["face_offsets"]
    sizes = np.diff(offsets)
    face = np.repeat(np.arange(len(sizes)), sizes)
    mirrored = (np.bincount(face, positions[corner_verts, 0]) / sizes)[face] < 0
    uvs = arrays["corner_uvs"].copy()
    uvs[:, 0] = (uvs[:, 0] - 0.25) * 0.96 + np.where(mirrored, 0.52, 0.0)
    obj.data.uv_layers[corpus.UV_NAME].data.foreach_set("uv", uvs.ravel())
    obj.data.update()
    return obj


MESHES = {"uv_sphere": corpus.uv_sphere, "suzanne": corpus.suzanne, "mirrored": mirrored_islands}


def loop_triangles(mesh):
    tris = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", tris)
    return tris.reshape(-1, 3)


def mesh_frames(obj, tangents="mikktspace", unit_normal=False):
    """(frames, arrays) at SIZE², rasterized on the mesh's render triangles."""
    arrays = mesh_arrays(obj.data)
    tris = loop_triangles(obj.data)
    if tangents == "render":
        t, s = render_tangents(arrays["positions"], arrays["corner_verts"], arrays["corner_normals"],
                               arrays["corner_uvs"], tris)
    else:
        t, s = mikktspace(**arrays)
    raster = rasterize_uv(arrays["positions"], arrays["corner_verts"], arrays["face_offsets"],
                          arrays["corner_uvs"], (SIZE, SIZE), corner_tris=tris)
    return texel_frames(raster, arrays["corner_normals"], t, s, unit_normal=unit_normal), arrays


def front_facing(frames, arrays):
    """Texels whose interpolated normal is on the front of their triangle. Cycles bakes the others as seen from
    behind (it aims the bake ray along the smooth normal) and negates the Normal Map node's output there, so
    they measure its back-face rule, not the frame. Suzanne has 80 of them at 128² (0.7%), the others none."""
    p = arrays["positions"][arrays["corner_verts"][frames.raster.triangles]].astype(np.float64)
    geometric = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    inside = frames.inside
    facing = np.zeros(inside.shape, bool)
    facing[inside] = np.einsum("ij,ij->i", frames.normal[inside], geometric[frames.raster.triangle[inside]]) > 0
    return facing


def image(name, colour):
    rows, cols = colour.shape[:2]
    img = bpy.data.images.new(name, cols, rows, alpha=False, float_buffer=True, is_data=True)
    img.colorspace_settings.is_data = True  # before the pixels: 5.x regenerates them on this change
    rgba = np.ones((rows, cols, 4), np.float32)
    rgba[..., :3] = colour[::-1]  # Blender rows go bottom-up
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    return img


def decoding_material(map_image, space, target):
    """UV -> Image (Closest) -> Normal Map (space) -> Diffuse; the bake writes into `target`'s node."""
    material = compat.new_node_material("decode " + space)
    tree = material.node_tree
    tree.nodes.clear()
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = corpus.UV_NAME
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = map_image
    texture.interpolation = 'Closest'
    texture.extension = 'EXTEND'
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    normal_map.space = space
    normal_map.uv_map = corpus.UV_NAME
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
    tree.links.new(texture.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], diffuse.inputs["Normal"])
    tree.links.new(diffuse.outputs["BSDF"], output.inputs["Surface"])
    bake_node = tree.nodes.new("ShaderNodeTexImage")
    bake_node.image = target
    tree.nodes.active = bake_node
    return material


def cycles_bake(obj, map_vectors, map_space, bake_space):
    """(normals (SIZE, SIZE, 3) decoded, baked mask): Cycles' NORMAL bake in `bake_space` of the map decoded
    by the Normal Map node in `map_space`."""
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    target = image("target", np.broadcast_to(np.float32(UNBAKED), (SIZE, SIZE, 3)))
    material = decoding_material(image("map", encode_normals(map_vectors)), map_space, target)
    obj.data.materials.clear()
    obj.data.materials.append(material)
    view_layer = bpy.context.view_layer
    for other in view_layer.objects:
        other.select_set(other == obj)
    view_layer.objects.active = obj
    view_layer.update()
    with bpy.context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                                   selected_editable_objects=[obj]):
        result = bpy.ops.object.bake(type='NORMAL', normal_space=bake_space, normal_r='POS_X', normal_g='POS_Y',
                                     normal_b='POS_Z', margin=0, use_selected_to_active=False,
                                     target='IMAGE_TEXTURES', use_clear=False)
    assert result == {'FINISHED'}
    pixels = np.empty(SIZE * SIZE * 4, np.float32)
    target.pixels.foreach_get(pixels)
    normals = decode_normals(pixels.reshape(SIZE, SIZE, 4)[::-1, :, :3] - np.float32(COMPRESS_BIAS))
    baked = np.abs(np.linalg.norm(normals, axis=2) - 1) < 1e-3
    return normals, baked


def tangent_space_map():
    """A tangent-space map tilted up to ~25 degrees in every direction (slopes of two sinusoids)."""
    i, j = np.mgrid[0:SIZE, 0:SIZE] / SIZE
    height = 0.04 * np.sin(2 * np.pi * 3 * j) * np.cos(2 * np.pi * 2 * i) + 0.03 * np.sin(2 * np.pi * 5 * (i + j))
    return height_to_normal(height.astype(np.float32), texel_size=(1.0 / SIZE, 1.0 / SIZE))


def object_space_map(frames, arrays):
    """An object-space map: the shading normal tilted by a smooth field of the position (up to ~30 degrees)."""
    p = frames.raster.interpolate(arrays["positions"][arrays["corner_verts"]])
    field = np.stack([np.sin(5 * p[..., 0]), np.cos(4 * p[..., 1]), np.sin(6 * p[..., 2])], axis=-1)
    normal = frames.normal / np.maximum(np.linalg.norm(frames.normal, axis=2, keepdims=True), 1e-12)
    tilted = normal + 0.5 * field
    tilted /= np.linalg.norm(tilted, axis=2, keepdims=True)
    tilted[~frames.inside] = (0.0, 0.0, 1.0)
    return tilted.astype(np.float32)


def measured(ours, theirs, mask):
    angles = angle_between_deg(ours, theirs)[mask]
    return angles.mean(), np.percentile(angles, 95), angles.max()


def assert_matches_cycles(obj, frames, arrays, map_vectors, map_space, bake_space, convert, flat):
    """Our conversion of the map against Cycles' bake of its decode: within 0.05 degrees mean, 0.1 p95, on the
    texels inside islands that Cycles baked from the front; and `flat` (the map ignored) off by degrees."""
    cycles, baked = cycles_bake(obj, map_vectors, map_space, bake_space)
    compared = frames.inside & baked & front_facing(frames, arrays)
    assert compared.sum() > 0.95 * frames.inside.sum()
    mean, p95, worst = measured(convert(map_vectors, frames), cycles, compared)
    assert mean <= 0.05, (mean, p95, worst)
    assert p95 <= 0.1, (mean, p95, worst)
    # The map tilts the normals far more than that: a conversion that ignored it would fail by degrees.
    assert measured(flat, cycles, compared)[0] > 5.0


@pytest.mark.parametrize("name", sorted(MESHES))
def test_tangent_to_object_matches_cycles_normal_map_node(blender, name):
    obj = MESHES[name]()
    frames, arrays = mesh_frames(obj, tangents="render", unit_normal=NORMAL_MAP_UNIT_NORMAL)
    assert_matches_cycles(obj, frames, arrays, tangent_space_map(), 'TANGENT', 'OBJECT', tangent_to_object,
                          flat=frames.normal)


@pytest.mark.parametrize("name", sorted(MESHES))
def test_object_to_tangent_matches_cycles_tangent_bake(blender, name):
    obj = MESHES[name]()
    frames, arrays = mesh_frames(obj)
    assert_matches_cycles(obj, frames, arrays, object_space_map(frames, arrays), 'OBJECT', 'TANGENT',
                          object_to_tangent, flat=np.broadcast_to(np.float32((0, 0, 1)), frames.normal.shape))


@pytest.mark.parametrize("name", sorted(MESHES))
def test_round_trip_tangent_object_tangent(blender, name):
    frames, _ = mesh_frames(MESHES[name]())
    ts_map = tangent_space_map()
    back = object_to_tangent(tangent_to_object(ts_map, frames), frames)
    angles = angle_between_deg(back, ts_map)[frames.inside]
    assert angles.max() <= 0.05
    assert angles.mean() <= 0.001


def test_mirrored_mesh_has_islands_of_both_handedness(blender):
    frames, _ = mesh_frames(mirrored_islands())
    signs = frames.sign[frames.inside]
    assert (signs == -1).sum() > 0.4 * signs.size
    assert (signs == 1).sum() > 0.4 * signs.size

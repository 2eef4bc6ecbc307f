"""A Cycles render decoded through BumpLab's tangent attributes matches the built-in Normal Map node's."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab.compat import new_node_material  # noqa: E402
from bumplab.blender.tangents import compute_tangents_for_object  # noqa: E402
from bumplab.shading.tangent_frame import TANGENT_DECODE, ensure_tangent_decode_group  # noqa: E402

import tangent_corpus as corpus  # noqa: E402

RESOLUTION = 64


def ngon_cylinder_object():
    """A smooth-shaded cylinder of 64 quads and two 64-gon caps with sharp rim edges, tilted so the camera
    sees a cap and the sides.

    Sharp edges, not flat caps: with flat caps Cycles shades the smooth sides with vertex normals that lean
    45 degrees into the caps, their interpolation is far from unit length, and the Normal Map node uses it
    unnormalized where shader nodes only see it normalized (measured: max 3e-2 on the sides).
    """
    obj = corpus.active_primitive(bpy.ops.mesh.primitive_cylinder_add, vertices=64, end_fill_type='NGON',
                                  calc_uvs=True, rotation=(0.9, 0.0, 0.4))
    mesh = obj.data
    corpus.shade_smooth(obj)
    z = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", z)
    z = z.reshape(-1, 3)[:, 2]
    edge_verts = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", edge_verts)
    edge_verts = edge_verts.reshape(-1, 2)
    sharp = mesh.attributes.new("sharp_edge", 'BOOLEAN', 'EDGE')
    sharp.data.foreach_set("value", (np.abs(z[edge_verts[:, 0]] - z[edge_verts[:, 1]]) < 1e-4).tolist())
    mesh.update()
    return obj


def normal_map_color(tree):
    """A procedural tangent-space normal map on the UV map: a mild tilt in every direction."""
    nodes, links = tree.nodes, tree.links
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = corpus.UV_NAME
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 6.0
    links.new(uv.outputs["UV"], noise.inputs["Vector"])
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = 'RGBA'
    mix.inputs["Factor"].default_value = 0.6
    mix.inputs["A"].default_value = (0.5, 0.5, 1.0, 1.0)
    links.new(noise.outputs["Color"], mix.inputs["B"])
    return mix.outputs["Result"]


def material(use_bumplab):
    mat = new_node_material("bumplab" if use_bumplab else "builtin")
    tree = mat.node_tree
    bsdf = tree.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.45
    color = normal_map_color(tree)
    if use_bumplab:
        decode = tree.nodes.new("ShaderNodeGroup")
        decode.node_tree = ensure_tangent_decode_group()
        tree.links.new(color, decode.inputs["Color"])
        tree.links.new(decode.outputs["Normal"], bsdf.inputs["Normal"])
    else:
        normal_map = tree.nodes.new("ShaderNodeNormalMap")
        normal_map.space = 'TANGENT'
        normal_map.uv_map = corpus.UV_NAME
        tree.links.new(color, normal_map.inputs["Color"])
        tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def setup_scene():
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    scene.cycles.seed = 0
    scene.cycles.use_animated_seed = False
    # Direct light from a sun of zero angle only: no random light or bounce sampling that a tiny normal
    # difference would decorrelate into noise.
    scene.cycles.max_bounces = 0
    scene.render.resolution_x = scene.render.resolution_y = RESOLUTION
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.image_settings.color_depth = '32'
    world = bpy.data.worlds.new("world")
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", 'SUN'))
    sun.data.energy = 4.0
    sun.data.angle = 0.0
    sun.rotation_euler = (0.6, 0.3, 0.8)
    scene.collection.objects.link(sun)
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.location = (0.0, -6.0, 0.0)
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    camera.data.lens = 70
    scene.collection.objects.link(camera)
    scene.camera = camera
    return scene


def render(scene, path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(image.size[0] * image.size[1] * image.channels, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(RESOLUTION, RESOLUTION, -1)[:, :, :3]


def test_decode_group_matches_the_normal_map_node_in_cycles(blender, tmp_path):
    scene = setup_scene()
    obj = ngon_cylinder_object()
    assert max(p.loop_total for p in obj.data.polygons) > 4
    compute_tangents_for_object(obj)

    obj.data.materials.append(material(use_bumplab=False))
    builtin = render(scene, tmp_path / "builtin.exr")
    obj.data.materials[0] = material(use_bumplab=True)
    ours = render(scene, tmp_path / "bumplab.exr")

    lit = builtin.max(axis=2) > 0.06  # pixels of the object, not the background
    assert lit.mean() > 0.2, "the object should fill a good part of the frame"
    difference = np.abs(ours - builtin)
    assert difference.mean() < 1e-3, f"mean {difference.mean():.2e}"
    assert difference.max() < 1e-2, f"max {difference.max():.2e}"
    # The normal map changes the picture at all: a flat decode would not pass by accident.
    obj.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Normal"].links[0].is_muted = True
    flat = render(scene, tmp_path / "flat.exr")
    assert np.abs(flat - builtin).mean() > 10 * max(difference.mean(), 1e-4)


def test_decode_group_is_reused(blender):
    first = ensure_tangent_decode_group()
    assert ensure_tangent_decode_group() == first
    assert [g.name for g in bpy.data.node_groups].count(TANGENT_DECODE) == 1
    assert {s.name for s in first.interface.items_tree if s.in_out == 'INPUT'} == {"Color", "Strength"}
    assert "Normal" in {s.name for s in first.interface.items_tree if s.in_out == 'OUTPUT'}

"""Cycles renders read back as passes: a sphere's normals, depth and coverage against geometry."""

import math

import numpy as np
import pytest


@pytest.fixture
def sphere_scene(blender):
    bpy = blender
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=64, ring_count=32)
    bpy.ops.object.shade_smooth()
    light = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    scene.collection.objects.link(light)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = 3.0
    camera.location = (0.0, -5.0, 0.0)
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    return scene


def test_sphere_passes_match_its_geometry(sphere_scene):
    from bumplab.blender.render import configure_render, render_passes

    configure_render(sphere_scene, samples=4, resolution=(48, 48))
    passes, seconds = render_passes(sphere_scene)
    assert seconds > 0
    assert all(len(o.data.materials) == 0 for o in sphere_scene.objects if o.type == 'MESH'), "stand-in left behind"
    assert not [m for m in __import__("bpy").data.materials if m.name.startswith("bumplab_probe")]
    assert passes["combined"].shape == (48, 48, 4) and passes["normal"].shape == (48, 48, 3)
    # An orthographic view of a unit sphere covers a disc of radius 1 in a 3 m wide frame.
    covered = passes["alpha"] > 0.5
    assert covered.mean() == pytest.approx(math.pi / 9.0, abs=0.03)
    rows, cols = np.nonzero(covered)
    x = (cols + 0.5) / 48 * 3.0 - 1.5
    z = 1.5 - (rows + 0.5) / 48 * 3.0          # row 0 is the top of the image
    y = -np.sqrt(np.clip(1.0 - x * x - z * z, 0.0, None))
    expected = np.stack([x, y, z], axis=1)
    normals = passes["normal"][covered]
    inner = (x * x + z * z) < 0.8              # away from the limb, where pixels are only part sphere
    cosine = np.einsum("ij,ij->i", normals[inner], expected[inner]) / np.linalg.norm(normals[inner], axis=1)
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).mean() < 3.0
    depth = passes["depth"][covered][inner]
    assert np.abs(depth - (5.0 + y[inner])).mean() < 0.02


def test_probes_leave_the_materials_as_they_were(sphere_scene):
    import bpy

    from bumplab import compat
    from bumplab.blender.render import configure_render, render_passes

    material = compat.new_node_material("Probed")
    sphere = [o for o in sphere_scene.objects if o.type == 'MESH'][0]
    sphere.data.materials.append(material)
    before = sorted(n.name for n in material.node_tree.nodes), len(material.node_tree.links)
    configure_render(sphere_scene, samples=1, resolution=(16, 16))
    passes, _ = render_passes(sphere_scene)
    assert (sorted(n.name for n in material.node_tree.nodes), len(material.node_tree.links)) == before
    active = [n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output]
    assert len(active) == 1
    assert sphere_scene.view_settings.view_transform == bpy.context.scene.view_settings.view_transform
    assert passes["combined"][..., :3].max() > 0.0

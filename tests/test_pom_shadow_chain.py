"""The self-shadow node chain in Cycles against the numpy reference (`bake.parallax.pom_shadow`), the Sun lamp's
driver, the operator, and 5.3's shader-read limit with shadows.

The probe of tests/test_pom_chain.py emits (u, v, 1) at the shifted UV; the shadow's Mix Shader multiplies it by
the light's visibility, so a bake's blue channel is the visibility itself. 32 x 32 px bakes, 1 sample.
"""

import math

import numpy as np
import pytest
from test_materials import N, SCALE, _heights, _view
from test_pom_chain import _bake, _build, _texel_uvs, tile  # noqa: F401 (the fixture)

VIEW_ANGLE = 50.0
LIGHT = _view(82.0, azimuth=2.2)  # towards the light: low (8 degrees above the plane), across the ridges


def _reference(per_metre, steps, shadow_steps, wrap=True, softness=0.0, light=LIGHT):
    from bumplab.bake.parallax import pom_hit, pom_shadow

    hit, covered = pom_hit(_heights(), _texel_uvs(), np.array(_view(VIEW_ANGLE)), SCALE, per_metre, steps, 5,
                           wrap=wrap)
    return pom_shadow(_heights(), hit, np.array(light), SCALE, per_metre, shadow_steps, softness, wrap), covered


@pytest.mark.parametrize("wrap", [True, False])
def test_the_chains_hard_shadow_is_the_references(tile, wrap):
    bpy, obj = tile
    per_metre = _build(bpy, obj, VIEW_ANGLE, 16, 5, wrap=wrap, light=LIGHT, shadow_steps=12)
    visibility = _bake(bpy, obj)[..., 2]
    expected, covered = _reference(per_metre, 16, 12, wrap)
    assert 0.1 < 1.0 - expected[covered].mean() < 0.7  # a real share in shadow
    assert set(np.unique(visibility)) <= {0.0, 1.0}
    # float32 against float64: a sample within rounding of the surface may flip; allow a texel in 200.
    assert (visibility[covered] != expected[covered]).mean() <= 0.005


def test_soft_shadows_fade_as_the_reference_does(tile):
    bpy, obj = tile
    per_metre = _build(bpy, obj, VIEW_ANGLE, 16, 5, light=LIGHT, shadow_steps=12, shadow_softness=0.3)
    visibility = _bake(bpy, obj)[..., 2]
    expected, _ = _reference(per_metre, 16, 12, softness=0.3)
    assert ((expected > 0.05) & (expected < 0.95)).mean() > 0.02  # a penumbra to compare
    assert np.percentile(np.abs(visibility - expected), 99) < 1e-3


def test_the_operator_follows_the_sun_when_it_turns_and_clear_removes_its_drivers(tile):
    from bumplab.bake.parallax import pom_shadow
    from bumplab.blender.texel_density import uv_per_metre

    bpy, obj = tile
    material = obj.active_material
    tree = material.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    emission = tree.nodes.new("ShaderNodeEmission")
    lift = tree.nodes.new("ShaderNodeVectorMath")
    lift.operation = 'ADD'
    lift.inputs[1].default_value = (0.0, 0.0, 1.0)
    tree.links.new(coords.outputs["UV"], lift.inputs[0])
    tree.links.new(lift.outputs[0], emission.inputs["Color"])
    surface = tree.get_output_node('ALL').inputs["Surface"]
    tree.links.new(emission.outputs[0], surface)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    bpy.context.scene.collection.objects.link(sun)

    def aim(angle, azimuth):
        # The lamp shines along its -Z: turn +Z towards (angle from the normal, azimuth).
        sun.rotation_euler = (0.0, math.radians(angle), azimuth)

    def visibility():
        bpy.context.view_layer.update()
        baked = _bake(bpy, obj)[..., 2]
        # A bake looks along the normal, so the march hits where it starts: the texel's own UV.
        expected = pom_shadow(_heights(), _texel_uvs(), np.array(sun.matrix_world.col[2][:3]), SCALE,
                              uv_per_metre(obj, "UVMap"), 8)
        assert (baked != expected).mean() <= 0.005
        return baked

    aim(0.0, 0.0)
    assert bpy.ops.bumplab.setup_material(technique='POM', height_image="Height", height_scale=SCALE, steps=8,
                                          refine=2, shadow_light="Sun", shadow_steps=8) == {'FINISHED'}
    drivers = tree.animation_data.drivers
    assert len(drivers) == 3 and all(d.driver.is_simple_expression and d.driver.is_valid for d in drivers)
    assert visibility().mean() == 1.0  # the sun overhead
    aim(84.0, 0.4)
    assert 0.2 < 1.0 - visibility().mean() < 0.8  # the same material: only the lamp turned
    # Whatever turns the lamp: a parent, a quaternion.
    parent = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.rotation_euler = (0.4, -0.2, 1.1)
    sun.parent = parent
    sun.rotation_mode = 'QUATERNION'
    sun.rotation_quaternion = (0.9, 0.2, -0.3, 0.1)
    bpy.context.view_layer.update()
    towards = tree.nodes["bumplab_shadow_light"].inputs
    expected = sun.matrix_world.to_3x3().normalized().col[2]
    assert max(abs(towards[i].default_value - expected[i]) for i in range(3)) < 1e-5

    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert surface.links[0].from_node == emission
    assert tree.animation_data is None


def test_a_shadow_light_that_is_not_a_sun_is_refused_and_nothing_changes(tile):
    bpy, obj = tile
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    bpy.context.scene.collection.objects.link(lamp)
    tree = obj.active_material.node_tree
    before = len(tree.nodes)
    for name in ("Lamp", "Nothing"):
        with pytest.raises(RuntimeError, match="Sun"):
            bpy.ops.bumplab.setup_material(technique='POM', height_image="Height", height_scale=SCALE, steps=4,
                                           refine=1, shadow_light=name, shadow_steps=4)
        assert len(tree.nodes) == before


def test_the_largest_chain_with_shadows_the_read_limit_admits_renders(tile):
    """5.3 renders an overflowing shader black; with the shadow march the read count must still be a safe bound."""
    from bumplab import compat
    from bumplab.bake.parallax import NORMAL_SOURCES, pom_texture_reads
    from bumplab.shading import material_setup

    limit = compat.max_shader_texture_reads()
    if limit is None:
        pytest.skip("this Blender renders 261 reads; no limit to check")
    bpy, obj = tile
    normal_image = bpy.data.images.new("Normals", 8, 8, float_buffer=True)
    for wrap in (True, False):
        for normal in NORMAL_SOURCES:
            for shadow_steps in (8, 32):
                steps = limit - pom_texture_reads(0, 5, normal=normal, shadow_steps=shadow_steps)
                assert pom_texture_reads(steps, 5, normal=normal, shadow_steps=shadow_steps) == limit
                material_setup.clear(obj.active_material)
                _build(bpy, obj, 60.0, steps, 5, wrap=wrap, normal_source=normal, normal_image=normal_image,
                       light=(0.0, 0.0, 1.0), shadow_steps=shadow_steps)
                baked = _bake(bpy, obj, 8)
                # An overflowing shader renders black; the light overhead leaves the probe's blue at 1.
                assert baked[..., 2].max() == 1.0, (wrap, normal, shadow_steps)

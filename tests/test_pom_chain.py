"""The POM node chain in Cycles against the numpy reference: variants at grazing angles, the shading normal from
the height, the non-tiling cut (in a bake and in a camera render), the shader-stack limit, group versions.

Bakes of a 32 x 32 px emission probe with the eye direction injected (`view=`), 1 sample; one 24 x 24 px render.
"""

import math

import numpy as np
import pytest
from test_materials import N, SCALE, _heights, _height_image, _plane, _view


def _uv_probe(material):
    """Emission of (u, v, 1): a bake writes the UV each texel sees, and 0 where the surface is cut."""
    tree = material.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    lift = tree.nodes.new("ShaderNodeVectorMath")
    lift.operation = 'ADD'
    lift.inputs[1].default_value = (0.0, 0.0, 1.0)
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.name = "probe"
    tree.links.new(coords.outputs["UV"], lift.inputs[0])
    tree.links.new(lift.outputs[0], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], tree.get_output_node('ALL').inputs["Surface"])


def _normal_probe(material):
    """The probe emits 0.5 + 0.5 n of the shading normal the setup put into the Principled BSDF."""
    tree = material.node_tree
    source = tree.nodes["Principled BSDF"].inputs["Normal"].links[0].from_socket
    encode = tree.nodes.new("ShaderNodeVectorMath")
    encode.operation = 'MULTIPLY_ADD'
    encode.inputs[1].default_value = encode.inputs[2].default_value = (0.5, 0.5, 0.5)
    tree.links.new(source, encode.inputs[0])
    tree.links.new(encode.outputs[0], tree.nodes["probe"].inputs["Color"])


def _bake(bpy, obj, size=N):
    material = obj.active_material
    image = bpy.data.images.new(f"Bake {obj.name}", size, size, float_buffer=True)
    target = material.node_tree.nodes.new("ShaderNodeTexImage")
    target.image = image
    material.node_tree.nodes.active = target
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.render.bake.margin = 0
    for other in bpy.context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.bake(type='EMIT')
    material.node_tree.nodes.remove(target)
    pixels = np.empty(size * size * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(size, size, 4)[..., :3].astype(np.float64)  # rows bottom-up: [v index, u index]


def _texel_uvs():
    centres = (np.arange(N) + 0.5) / N
    return np.stack(np.meshgrid(centres, centres), axis=-1)


def _build(bpy, obj, angle, steps, refine, variant="RELIEF", wrap=True, **kwargs):
    from bumplab.blender.texel_density import uv_per_metre
    from bumplab.blender.tangents import compute_tangents_for_object
    from bumplab.shading import material_setup

    material = obj.active_material
    if "probe" not in material.node_tree.nodes:
        _uv_probe(material)
    compute_tangents_for_object(obj, "UVMap")
    per_metre = uv_per_metre(obj, "UVMap")
    material_setup.build_parallax(material, bpy.data.images["Height"], SCALE, "UVMap", "UVMap", per_metre, "POM",
                                  steps, refine, wrap, view=_view(angle), variant=variant, **kwargs)
    return per_metre


@pytest.fixture
def tile(addon):
    bpy = addon
    _height_image(bpy)
    return bpy, _plane(bpy)


@pytest.mark.parametrize("variant, angle, steps", [("STEEP", 85.0, 24), ("POM", 89.0, 48), ("RELIEF", 87.0, 32)])
def test_each_variant_in_cycles_matches_the_reference_at_grazing_angles_and_so_does_its_normal(
        tile, variant, angle, steps):
    from bumplab.bake.parallax import height_normal_ts, hit_error_texels, pom_hit

    bpy, obj = tile
    per_metre = _build(bpy, obj, angle, steps, 5, variant)
    baked = _bake(bpy, obj)
    reference, covered = pom_hit(_heights(), _texel_uvs(), np.array(_view(angle)), SCALE, per_metre, steps, 5,
                                 variant)
    assert covered.all() and np.all(baked[..., 2] == 1.0)  # tiling covers everything
    error = hit_error_texels(baked[..., :2], reference, (N, N))
    assert hit_error_texels(reference, _texel_uvs(), (N, N)).mean() > 5.0  # shifted by texels: a real test
    # float32 against float64: a sample within rounding of the surface may flip between hit and miss, which moves
    # steep parallax by one step; the interpolating variants pass continuously through such a tie.
    spacing = SCALE * math.tan(math.radians(angle)) * max(per_metre) * N / steps
    assert np.percentile(error, 99) <= 0.1 and error.max() <= (spacing if variant == "STEEP" else 0.1), \
        f"max {error.max():.3f} texels"

    _normal_probe(obj.active_material)
    normals = _bake(bpy, obj) * 2.0 - 1.0  # the plane's tangent frame is the world's axes
    expected = height_normal_ts(_heights(), reference, SCALE, per_metre)
    cosine = (normals * expected).sum(-1) / np.linalg.norm(normals, axis=-1)
    angle_deg = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
    assert np.degrees(np.arccos(expected[..., 2])).max() > 10.0  # the relief really tilts the normals
    assert np.percentile(angle_deg, 99) < 0.5, f"max {angle_deg.max():.3f} deg"


def test_pom_shades_with_the_baked_map_it_is_given_and_else_with_the_height(tile):
    from bumplab.shading import material_setup

    bpy, obj = tile
    tree = obj.active_material.node_tree
    normal_image = bpy.data.images.new("Normals", 8, 8, float_buffer=True)
    _build(bpy, obj, 60.0, 8, 2, normal_image=normal_image)  # as the operator builds it
    decode = tree.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node
    assert decode.bl_idname == "ShaderNodeNormalMap"
    assert decode.inputs["Color"].links[0].from_node.image == normal_image
    material_setup.clear(obj.active_material)
    _build(bpy, obj, 60.0, 8, 2, normal_image=normal_image, normal_source="HEIGHT")
    decode = tree.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node
    assert decode.name == "bumplab_height_normal_decode"
    assert decode.inputs["Color"].links[0].from_node.node_tree.name.startswith("bumplab_height_normal")


def test_not_tiling_cycles_cuts_the_tile_where_the_reference_does(tile):
    from bumplab.bake.parallax import hit_error_texels, pom_hit

    bpy, obj = tile
    angle, steps = 85.0, 32
    per_metre = _build(bpy, obj, angle, steps, 5, wrap=False)
    baked = _bake(bpy, obj)
    reference, covered = pom_hit(_heights(), _texel_uvs(), np.array(_view(angle)), SCALE, per_metre, steps, 5,
                                 wrap=False)
    assert 0.2 < covered.mean() < 0.8  # at 85 degrees a 0.1 m relief hides much of a 1 m tile behind its edge
    assert np.array_equal(baked[..., 2] > 0.5, covered)
    assert hit_error_texels(baked[..., :2][covered], reference[covered], (N, N)).max() <= 0.5


def test_a_non_tiling_pom_tile_renders_transparent_behind_its_edge_and_clear_restores_it(tile, tmp_path):
    """The operator, as the sidebar runs it with Tiling off: the Mix with a Transparent BSDF really lets the
    render see through where the eye's ray passes under the relief's edge."""
    from bumplab.bake.parallax import pom_hit
    from bumplab.benchmarks.pom import probe_camera, render_exr
    from bumplab.blender.texel_density import uv_per_metre

    bpy, obj = tile
    material = obj.active_material
    tree = material.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(coords.outputs["UV"], emission.inputs["Color"])
    surface = tree.get_output_node('ALL').inputs["Surface"]
    tree.links.new(emission.outputs[0], surface)
    view = _view(80.0, azimuth=math.pi / 2 + 0.3)
    probe_camera(bpy, view, 24)
    plain = render_exr(bpy, tmp_path / "plain.exr")
    on_tile = plain[..., 3] > 0.999
    bpy.context.scene.bumplab.wrap = False
    assert bpy.ops.bumplab.setup_material(technique='POM', height_image="Height", height_scale=SCALE, steps=32,
                                          refine=5) == {'FINISHED'}
    cut = render_exr(bpy, tmp_path / "cut.exr")
    _, covered = pom_hit(_heights(), plain[on_tile][:, :2], np.array(view), SCALE, uv_per_metre(obj, "UVMap"),
                         32, 5, wrap=False)
    alpha = cut[on_tile][:, 3]
    assert 0.05 < 1.0 - covered.mean() < 0.8  # some of the tile is behind the relief's edge
    assert np.all(alpha[covered] > 0.999) and np.all(alpha[~covered] < 0.001)

    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert surface.links[0].from_node == emission
    assert not any(n.get("bumplab") for n in tree.nodes)


def test_the_largest_chain_the_read_limit_admits_renders_on_every_variant_border_and_normal(tile):
    """5.3 renders an overflowing shader black; the operator's read check must admit only chains that render.
    Not tiling with the baked map's normal is the tightest: the largest admitted chain is the largest that renders."""
    from bumplab import compat
    from bumplab.bake.parallax import NORMAL_SOURCES, VARIANTS, pom_texture_reads
    from bumplab.shading import material_setup

    limit = compat.max_shader_texture_reads()
    if limit is None:
        pytest.skip("this Blender renders 261 reads; no limit to check")
    bpy, obj = tile
    normal_image = bpy.data.images.new("Normals", 8, 8, float_buffer=True)
    for variant in VARIANTS:
        for wrap in (True, False):
            for normal in NORMAL_SOURCES:
                steps = limit - pom_texture_reads(0, 5, variant, normal)
                assert pom_texture_reads(steps, 5, variant, normal) == limit
                material_setup.clear(obj.active_material)
                _build(bpy, obj, 70.0, steps, 5, variant, wrap, normal_source=normal, normal_image=normal_image)
                baked = _bake(bpy, obj, 8)
                assert baked[..., 2].max() == 1.0, (variant, wrap, normal)  # an overflowing shader renders black


def test_groups_an_older_bumplab_saved_are_left_alone_and_the_new_ones_are_not_duplicated(tile):
    from bumplab.shading import material_setup
    from bumplab.shading.parallax import VERSION_KEY

    bpy, obj = tile
    _build(bpy, obj, 60.0, 4, 1, wrap=False)
    first = {g.name for g in bpy.data.node_groups}
    old = [g for g in bpy.data.node_groups if g.get(VERSION_KEY)]
    assert {g.name for g in old} >= {"bumplab_pom_step", "bumplab_pom_clip", "bumplab_pom_resolve",
                                     "bumplab_height_normal"}
    for group in old:
        group[VERSION_KEY] = 1  # as if saved by an older BumpLab, whose materials still use them
        group.use_fake_user = True
    material_setup.clear(obj.active_material)
    _build(bpy, obj, 60.0, 4, 1, wrap=False)
    second = {g.name for g in bpy.data.node_groups}
    assert first <= second and len(second - first) == len(old)  # new groups beside the old ones
    material_setup.clear(obj.active_material)
    _build(bpy, obj, 60.0, 4, 1, wrap=False)
    assert {g.name for g in bpy.data.node_groups} == second  # and found again by the next setup

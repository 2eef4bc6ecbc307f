"""`bumplab.setup_material` / `bumplab.clear_material`: wiring, idempotence, restore, references, hard cases.

Cycles runs tiny here (32 px bakes, 1 sample) so the file stays well under a minute per Blender version.
"""

import json
import math

import numpy as np
import pytest

N = 32  # height map and bake resolution
SCALE = 0.1  # metres


def _heights(n=N):
    x = (np.arange(n) + 0.5) / n
    return 0.5 + 0.5 * np.sin(2 * np.pi * x)[None, :] * np.cos(2 * np.pi * x)[:, None]  # row 0 = top


def _height_image(bpy, heights=None, name="Height"):
    heights = _heights() if heights is None else heights
    rows, cols = heights.shape
    image = bpy.data.images.new(name, cols, rows, float_buffer=True)
    rgba = np.ones((rows, cols, 4), dtype=np.float32)
    rgba[..., :3] = heights[::-1, :, None]  # Blender stores rows bottom-up
    image.pixels.foreach_set(rgba.ravel())
    return image


def _plane(bpy, name="Plane", size=0.5, segments=1, uv=True, material=True):
    import bmesh
    from bumplab import compat

    bm = bmesh.new()
    try:
        if uv:
            bm.loops.layers.uv.new("UVMap")
        bmesh.ops.create_grid(bm, x_segments=segments, y_segments=segments, size=size, calc_uvs=uv)
        mesh = bpy.data.meshes.new(name)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if material:
        mesh.materials.append(compat.new_node_material(name))
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def _artist_nodes(material):
    """The artist's own tree: a colour texture on the UV map through a Mapping node, a roughness texture with
    an unlinked vector, and a normal map already in the BSDF's Normal."""
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdf = nodes["Principled BSDF"]
    coords = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    colour = nodes.new("ShaderNodeTexImage")
    colour.name = "Artist Colour"
    rough = nodes.new("ShaderNodeTexImage")
    rough.name = "Artist Roughness"
    normal_map = nodes.new("ShaderNodeNormalMap")
    links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], colour.inputs["Vector"])
    links.new(colour.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(rough.outputs["Color"], bsdf.inputs["Roughness"])
    links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])


def _snapshot(material):
    tree = material.node_tree
    return (sorted((n.name, n.bl_idname) for n in tree.nodes),
            sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
                   for l in tree.links),
            material.displacement_method, sorted(k for k in material.keys() if k.startswith("bumplab")))


def _object_snapshot(obj):
    return [(m.name, m.type) for m in obj.modifiers], sorted(k for k in obj.keys() if k.startswith("bumplab"))


def _bumplab_nodes(material):
    from bumplab.shading.nodes import is_bumplab
    return [n for n in material.node_tree.nodes if is_bumplab(n)]


def _setup(bpy, **kwargs):
    kwargs.setdefault("height_image", "Height")
    kwargs.setdefault("height_scale", SCALE)
    return bpy.ops.bumplab.setup_material(**kwargs)


TECHNIQUES = [("BUMP", {}), ("PARALLAX", {}), ("POM", {"steps": 8, "refine": 2}), ("DISPLACEMENT", {}),
              ("DISPLACEMENT", {"displacement_mode": 'MATERIAL'})]


@pytest.fixture
def scene(addon):
    bpy = addon
    _height_image(bpy)
    obj = _plane(bpy)
    _artist_nodes(obj.active_material)
    return bpy, obj, obj.active_material


# -- wiring -------------------------------------------------------------------------------------------------------

def test_bump_puts_a_bump_node_with_distance_equal_to_the_scale_over_the_artists_normal(scene):
    bpy, _obj, material = scene
    assert _setup(bpy, technique='BUMP') == {'FINISHED'}
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bump = bsdf.inputs["Normal"].links[0].from_node
    assert bump.bl_idname == "ShaderNodeBump"
    assert bump.inputs["Distance"].default_value == pytest.approx(SCALE)
    assert bump.inputs["Height"].links[0].from_node.image.name == "Height"
    assert bump.inputs["Normal"].links[0].from_node.bl_idname == "ShaderNodeNormalMap"  # artist's map kept
    frame = material.node_tree.nodes["bumplab_frame"]
    assert frame.label.startswith("BumpLab")
    assert all(n.parent == frame for n in _bumplab_nodes(material) if n != frame)


def test_parallax_routes_every_uv_consumer_through_the_shifted_uv(scene):
    bpy, obj, material = scene
    assert _setup(bpy, technique='PARALLAX') == {'FINISHED'}
    nodes = material.node_tree.nodes
    shifted = nodes["bumplab_parallax_offset"]
    assert nodes["Mapping"].inputs["Vector"].links[0].from_node == shifted
    assert nodes["Artist Roughness"].inputs["Vector"].links[0].from_node == shifted
    # the tangent frame is BumpLab's own MikkTSpace attributes, written by the setup
    assert nodes["bumplab_tangent_frame"].node_tree.name == "bumplab_tangent_decode"
    assert "bumplab_tangent" in obj.data.attributes and "bumplab_tangent_sign" in obj.data.attributes


@pytest.mark.parametrize("steps,refine", [(1, 0), (8, 3)])
def test_pom_unrolls_one_shared_step_group_and_rebuilds_when_the_count_changes(scene, steps, refine):
    bpy, _obj, material = scene
    _setup(bpy, technique='POM', steps=4, refine=1)
    assert _setup(bpy, technique='POM', steps=steps, refine=refine) == {'FINISHED'}
    step_nodes = [n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"
                  and n.node_tree.name.startswith("bumplab_pom_step")]
    assert len(step_nodes) == 1 + steps + refine
    assert len({n.node_tree.name for n in step_nodes}) == 1
    assert len([g for g in bpy.data.node_groups if g.name.startswith("bumplab_pom_step")]) == 1


def test_displacement_modifier_mode_adds_simple_subdivision_and_a_uv_displace(scene):
    bpy, obj, material = scene
    assert _setup(bpy, technique='DISPLACEMENT', subdivision=3, midlevel=0.5) == {'FINISHED'}
    subdivision, displace = obj.modifiers
    assert (subdivision.type, subdivision.subdivision_type, subdivision.levels) == ('SUBSURF', 'SIMPLE', 3)
    assert (displace.type, displace.texture_coords, displace.uv_layer) == ('DISPLACE', 'UV', "UVMap")
    assert displace.strength == pytest.approx(SCALE) and displace.mid_level == pytest.approx(0.5)
    assert not _bumplab_nodes(material)


def test_displacement_level_follows_the_texel_size(scene):
    bpy, obj, _material = scene
    _setup(bpy, technique='DISPLACEMENT')
    # a 1 m edge over 32 texels of 1/32 m: 2**5 segments
    assert obj.modifiers["bumplab_subdivision"].levels == 5


def test_displacement_material_mode_sets_the_method_node_and_adaptive_subdivision(scene):
    from bumplab import compat

    bpy, obj, material = scene
    assert _setup(bpy, technique='DISPLACEMENT', displacement_mode='MATERIAL') == {'FINISHED'}
    output = material.node_tree.get_output_node('ALL')
    node = output.inputs["Displacement"].links[0].from_node
    assert node.bl_idname == "ShaderNodeDisplacement" and node.space == 'WORLD'
    assert node.inputs["Scale"].default_value == pytest.approx(SCALE)
    assert material.displacement_method == 'DISPLACEMENT'
    assert compat.adaptive_subdivision_enabled(obj, obj.modifiers["bumplab_subdivision"])
    bpy.ops.bumplab.clear_material()
    assert len(obj.modifiers) == 0  # 5.x: the flag leaves with the modifier
    if not compat.has_modifier_adaptive_subdivision():
        assert not obj.cycles.use_adaptive_subdivision
        assert bpy.context.scene.cycles.feature_set == 'SUPPORTED'  # 4.x needed Experimental; clear undoes it


# -- non-destructive and idempotent ------------------------------------------------------------------------------

@pytest.mark.parametrize("technique,options", TECHNIQUES, ids=lambda v: v if isinstance(v, str) else "")
def test_setup_twice_equals_setup_once_and_clear_restores_the_artists_tree(scene, technique, options):
    bpy, obj, material = scene
    before, before_obj = _snapshot(material), _object_snapshot(obj)
    _setup(bpy, technique=technique, **options)
    once, once_obj = _snapshot(material), _object_snapshot(obj)
    _setup(bpy, technique=technique, **options)
    assert (_snapshot(material), _object_snapshot(obj)) == (once, once_obj)
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _snapshot(material) == before
    assert _object_snapshot(obj) == before_obj
    assert not [g for g in bpy.data.node_groups if g.name.startswith("bumplab_")]


def test_switching_techniques_replaces_only_bumplabs_part(scene):
    bpy, obj, material = scene
    before = _snapshot(material)
    for technique, options in TECHNIQUES + [("DISPLACEMENT", {}), ("BUMP", {})]:
        assert _setup(bpy, technique=technique, **options) == {'FINISHED'}
        on_material = technique != 'DISPLACEMENT' or options.get("displacement_mode") == 'MATERIAL'
        assert material.get("bumplab_technique") == (technique if on_material else None)
        assert bool(_bumplab_nodes(material)) == on_material
    assert [m.name for m in obj.modifiers] == []  # BUMP last: the displacement modifiers are gone
    bpy.ops.bumplab.clear_material()
    assert _snapshot(material) == before


def test_clear_restores_an_artist_link_the_setup_replaced(scene):
    bpy, _obj, material = scene
    _setup(bpy, technique='DISPLACEMENT', displacement_mode='MATERIAL')
    _setup(bpy, technique='BUMP')
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bpy.ops.bumplab.clear_material()
    assert bsdf.inputs["Normal"].links[0].from_node.bl_idname == "ShaderNodeNormalMap"
    assert not material.node_tree.get_output_node('ALL').inputs["Displacement"].is_linked
    assert material.displacement_method == 'BUMP'


def test_settings_come_from_the_scene_when_not_passed(scene):
    bpy, _obj, material = scene
    settings = bpy.context.scene.bumplab
    settings.height_image = bpy.data.images["Height"]
    settings.height_scale = 0.007
    settings.technique = 'BUMP'
    assert bpy.ops.bumplab.setup_material() == {'FINISHED'}
    bump = material.node_tree.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node
    assert bump.inputs["Distance"].default_value == pytest.approx(0.007)


# -- errors: a clear message and nothing changed -----------------------------------------------------------------

def _assert_refused(bpy, objs, match, **kwargs):
    before = [(_snapshot(o.active_material) if o.active_material and o.active_material.node_tree else None,
               _object_snapshot(o)) for o in objs]
    with pytest.raises(RuntimeError, match=match):
        _setup(bpy, **kwargs)
    after = [(_snapshot(o.active_material) if o.active_material and o.active_material.node_tree else None,
              _object_snapshot(o)) for o in objs]
    assert after == before


def test_a_material_without_principled_bsdf_is_refused_and_nothing_changes(scene):
    bpy, obj, _material = scene
    other = _plane(bpy, "No BSDF")
    tree = other.active_material.node_tree
    tree.nodes.remove(tree.nodes["Principled BSDF"])
    obj.select_set(True)
    _assert_refused(bpy, [obj, other], "No BSDF.*no Principled BSDF", technique='BUMP')


def test_an_object_without_uvs_is_refused_and_nothing_changes(scene):
    bpy, obj, _material = scene
    bare = _plane(bpy, "No UV", uv=False)
    obj.select_set(True)
    _assert_refused(bpy, [obj, bare], "no UV map", technique='DISPLACEMENT')


def test_a_linked_library_material_is_refused(scene, tmp_path):
    bpy, obj, _material = scene
    library = tmp_path / "library.blend"
    bpy.data.libraries.write(str(library), {bpy.data.materials["Plane"]})
    with bpy.data.libraries.load(str(library), link=True) as (data_from, data_to):
        data_to.materials = ["Plane"]
    linked = data_to.materials[0]
    assert linked.library is not None
    obj.material_slots[0].link = 'OBJECT'
    obj.material_slots[0].material = linked
    _assert_refused(bpy, [obj], "linked from a library", technique='BUMP')


def test_a_missing_height_image_is_refused(scene):
    bpy, obj, _material = scene
    _assert_refused(bpy, [obj], "no image named", technique='BUMP', height_image="Nope")


# -- references ----------------------------------------------------------------------------------------------------

def test_displaced_vertices_move_by_height_minus_midlevel_times_scale_along_the_normal(scene):
    from bumplab.bake.parallax import sample_bilinear

    bpy, obj, _material = scene
    midlevel = 0.5
    _setup(bpy, technique='DISPLACEMENT', subdivision=4, midlevel=midlevel)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph).to_mesh()
    try:
        count = len(evaluated.vertices)
        positions = np.empty(count * 3)
        evaluated.vertices.foreach_get("co", positions)
        positions = positions.reshape(-1, 3)
        corner_verts = np.empty(len(evaluated.loops), dtype=np.int64)
        evaluated.loops.foreach_get("vertex_index", corner_verts)
        uvs = np.empty(len(evaluated.loops) * 2)
        evaluated.uv_layers["UVMap"].data.foreach_get("uv", uvs)
    finally:
        obj.evaluated_get(depsgraph).to_mesh_clear()
    vertex_uv = np.zeros((count, 2))
    vertex_uv[corner_verts] = uvs.reshape(-1, 2)
    expected = (sample_bilinear(_heights(), vertex_uv) - midlevel) * SCALE
    error = np.abs(positions[:, 2] - expected) / SCALE  # the plane's normal is +Z; x, y stay on the grid
    assert error.max() <= 0.01, f"max error {error.max():.4%} of the scale"


def _probe_material(material):
    """Emission of the UV map, so a bake writes the (shifted) UV each pixel sees."""
    tree = material.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(coords.outputs["UV"], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], tree.get_output_node('ALL').inputs["Surface"])


def _bake_uv(bpy, obj, material):
    for other in bpy.context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    image = bpy.data.images.new(f"Bake {obj.name}", N, N, float_buffer=True)
    target = material.node_tree.nodes.new("ShaderNodeTexImage")
    target.image = image
    material.node_tree.nodes.active = target
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.render.bake.margin = 0
    bpy.ops.object.bake(type='EMIT')
    pixels = np.empty(N * N * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(N, N, 4)[..., :2].astype(np.float64)  # rows bottom-up: [v index, u index]


def _pixel_uvs():
    centres = (np.arange(N) + 0.5) / N
    return np.stack(np.meshgrid(centres, centres), axis=-1)


def _view(angle_deg, azimuth=0.3):
    a = math.radians(angle_deg)
    return (math.sin(a) * math.cos(azimuth), math.sin(a) * math.sin(azimuth), math.cos(a))


def _bake_technique(bpy, obj, technique, angle, scale=SCALE, steps=32, refine=5):
    from bumplab.blender.texel_density import uv_per_metre
    from bumplab.shading import material_setup

    from bumplab.blender.tangents import compute_tangents_for_object

    material = obj.active_material
    _probe_material(material)
    compute_tangents_for_object(obj, "UVMap")  # the frame parallax reads, as the operator writes it
    per_metre = uv_per_metre(obj, "UVMap")
    material_setup.build_parallax(material, bpy.data.images["Height"], scale, "UVMap", "UVMap", per_metre,
                                  technique, steps, refine, view=_view(angle))
    return _bake_uv(bpy, obj, material), per_metre


@pytest.fixture
def probe(addon):
    bpy = addon
    _height_image(bpy)
    return bpy, _plane(bpy)


@pytest.mark.parametrize("angle", [30.0, 70.0])
def test_pom_in_cycles_matches_the_numpy_ray_march_within_a_texel(probe, angle):
    from bumplab.bake.parallax import pom_uv

    bpy, obj = probe
    baked, pu = _bake_technique(bpy, obj, "POM", angle)
    reference = pom_uv(_heights(), _pixel_uvs(), np.array(_view(angle)), SCALE, pu, steps=32, refine=5)
    error = np.abs(baked - reference).max(axis=-1) * N
    assert np.abs(reference - _pixel_uvs()).max() * N > 1.0  # the shift is several texels: a real test
    assert error.max() <= 1.0, f"max {error.max():.3f} texels, mean {error.mean():.4f}"


def test_parallax_in_cycles_matches_the_closed_form(probe):
    from bumplab.bake.parallax import parallax_uv

    bpy, obj = probe
    baked, pu = _bake_technique(bpy, obj, "PARALLAX", 30.0)
    reference = parallax_uv(_heights(), _pixel_uvs(), np.array(_view(30.0)), SCALE, pu)
    assert np.abs(baked - reference).max() * N <= 0.05


def _most_steps():
    """256 steps where Cycles takes them; else as many as one chain may read the height (see compat)."""
    from bumplab import compat

    limit = compat.max_shader_texture_reads()
    return 256 if limit is None else limit - 1


def test_grazing_view_stays_finite_with_the_shift_clamped(probe):
    from bumplab.bake.parallax import POM_MAX_ANGLE

    bpy, obj = probe
    baked, pu = _bake_technique(bpy, obj, "POM", 89.9, steps=_most_steps(), refine=0)
    shift = np.hypot(*(baked - _pixel_uvs()).transpose(2, 0, 1))
    assert np.all(np.isfinite(baked))
    assert shift.max() <= SCALE * max(pu) * math.tan(math.radians(POM_MAX_ANGLE)) * 1.001


@pytest.mark.parametrize("technique", ["PARALLAX", "POM"])
def test_height_scale_zero_looks_exactly_like_no_effect(probe, technique):
    bpy, obj = probe
    baked, _pu = _bake_technique(bpy, obj, technique, 70.0, scale=0.0)
    plain = _plane(bpy, "Plain")
    _probe_material(plain.active_material)
    assert np.array_equal(baked, _bake_uv(bpy, plain, plain.active_material))


def test_negative_scale_marches_below_the_surface(probe):
    from bumplab.bake.parallax import pom_uv

    bpy, obj = probe
    baked, pu = _bake_technique(bpy, obj, "POM", 50.0, scale=-SCALE, steps=16, refine=3)
    reference = pom_uv(_heights(), _pixel_uvs(), np.array(_view(50.0)), -SCALE, pu, steps=16, refine=3)
    assert np.abs(baked - reference).max() * N <= 1.0


def test_pom_beyond_the_texture_read_limit_is_refused_where_cycles_would_render_black(scene):
    from bumplab import compat

    bpy, obj, material = scene
    limit = compat.max_shader_texture_reads()
    if limit is None:
        assert _setup(bpy, technique='POM', steps=256, refine=5) == {'FINISHED'}
        return
    _assert_refused(bpy, [obj], "runs out of shader stack", technique='POM', steps=limit, refine=0)


def test_the_texture_read_limit_is_where_cycles_really_overflows(probe):
    from bumplab import compat

    limit = compat.max_shader_texture_reads()
    if limit is None:
        pytest.skip("this Blender renders 261 reads; no limit to check")
    bpy, obj = probe
    baked, _pu = _bake_technique(bpy, obj, "POM", 70.0, steps=limit, refine=0)  # limit + 1 reads
    assert np.all(baked == 0.0)  # the overflowing shader renders black


# -- NORMAL: the baked map, and agreement with BUMP ---------------------------------------------------------------

def test_normal_bakes_the_map_once_at_the_objects_texel_size_and_rebakes_when_stale(scene):
    from bumplab.bake.normals import height_to_normal

    bpy, _obj, material = scene
    assert _setup(bpy, technique='NORMAL') == {'FINISHED'}
    decode = material.node_tree.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node
    assert decode.bl_idname == "ShaderNodeNormalMap" and decode.space == 'TANGENT' and decode.uv_map == "UVMap"
    image = decode.inputs["Color"].links[0].from_node.image
    pixels = np.empty(N * N * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    baked = pixels.reshape(N, N, 4)[::-1, :, :3] * 2.0 - 1.0
    filter_name = bpy.context.scene.bumplab.filter.lower()
    expected = height_to_normal(_heights(), texel_size=(1.0 / N, 1.0 / N), scale=SCALE, filter=filter_name)
    assert np.abs(baked - expected).max() < 1e-5  # a 1 m plane: one UV unit is a metre, a texel 1/32 m
    assert image.packed_file is not None  # saved with the .blend
    stamp = image["bumplab_bake"]
    _setup(bpy, technique='NORMAL')
    assert image["bumplab_bake"] == stamp and bpy.data.images.get(image.name) == image  # fresh: kept
    _setup(bpy, technique='NORMAL', height_scale=2 * SCALE)
    assert json.loads(image["bumplab_bake"])["scale"] == pytest.approx(2 * SCALE)  # stale: baked again


def _bake_tangent_normals(bpy, obj):
    material = obj.active_material
    image = bpy.data.images.new(f"Normals {obj.name}", N, N, float_buffer=True)
    target = material.node_tree.nodes.new("ShaderNodeTexImage")
    target.image = image
    material.node_tree.nodes.active = target
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.render.bake.margin = 0
    scene.render.bake.normal_space = 'TANGENT'
    bpy.ops.object.bake(type='NORMAL')
    pixels = np.empty(N * N * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    normals = pixels.reshape(N, N, 4)[..., :3].astype(np.float64) * 2.0 - 1.0
    return normals / np.linalg.norm(normals, axis=-1, keepdims=True)


def test_bump_and_normal_shade_alike_on_a_plane_seen_head_on(addon):
    bpy = addon
    _height_image(bpy)
    results = {}
    for technique in ("BUMP", "NORMAL"):
        obj = _plane(bpy, technique.title())
        for other in bpy.context.selected_objects:
            other.select_set(other == obj)
        assert _setup(bpy, technique=technique) == {'FINISHED'}
        results[technique] = _bake_tangent_normals(bpy, obj)
    cosine = np.clip((results["BUMP"] * results["NORMAL"]).sum(axis=-1), -1.0, 1.0)
    angle = np.degrees(np.arccos(cosine))
    tilt = np.degrees(np.arccos(np.clip(results["NORMAL"][..., 2], -1.0, 1.0)))
    assert tilt.max() > 10.0  # the relief really tilts the normals
    assert angle.mean() < 2.0, f"mean {angle.mean():.3f} deg, max {angle.max():.3f} deg"


@pytest.mark.parametrize("technique", ["BUMP", "NORMAL", "PARALLAX", "POM", "DISPLACEMENT"])
def test_the_technique_panel_draws_each_techniques_options(addon, technique):
    from test_panels import Context, RecordingLayout, _draw_with

    bpy = addon
    bpy.context.scene.bumplab.technique = technique
    layout = RecordingLayout(bpy)
    _draw_with(bpy.types.BUMPLAB_PT_view3d_technique, layout, Context(bpy))
    assert layout.record["errors"] == []
    assert {"bumplab.setup_material", "bumplab.clear_material"} <= set(layout.record["operators"])
    drawn = {p.split(".", 1)[1] for p in layout.record["props"]}
    assert {'POM': {"steps", "refine"}, 'DISPLACEMENT': {"displacement_mode", "subdivision", "midlevel"}}.get(
        technique, set()) <= drawn


# -- the real eye direction: a camera render ----------------------------------------------------------------------

def _render_exr(bpy, path):
    from bumplab.bake.images import read_image

    scene = bpy.context.scene
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_image(str(path)).astype(np.float64)


def test_pom_in_a_camera_render_follows_the_eye_direction(probe, tmp_path):
    """Bakes inject the view vector; a render checks the one Geometry > Incoming gives, sign included."""
    from mathutils import Vector

    from bumplab.bake.parallax import pom_uv
    from bumplab.blender.texel_density import uv_per_metre

    bpy, obj = probe
    _probe_material(obj.active_material)
    view = _view(50.0)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = 0.6
    camera.location = [3.0 * c for c in view]
    camera.rotation_euler = (-Vector(view)).to_track_quat('-Z', 'Y').to_euler()
    scene = bpy.context.scene
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.filter_size = 0.01  # one ray through each pixel centre, the same ray in both renders
    scene.render.film_transparent = True
    scene.render.resolution_x = scene.render.resolution_y = 24
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.image_settings.color_depth = '32'
    scene.view_settings.view_transform = 'Standard'
    plain = _render_exr(bpy, tmp_path / "plain.exr")  # the UV each pixel's ray meets on the plane
    assert _setup(bpy, technique='POM') == {'FINISHED'}
    shifted = _render_exr(bpy, tmp_path / "pom.exr")
    covered = plain[..., 3] > 0.999
    assert covered.mean() > 0.5
    uv0 = plain[covered][:, :2]
    reference = pom_uv(_heights(), uv0, np.array(view), SCALE, uv_per_metre(obj, "UVMap"), steps=32, refine=5)
    error = np.abs(shifted[covered][:, :2] - reference).max(axis=-1) * N
    assert np.abs(reference - uv0).max() * N > 2.0
    assert error.max() <= 1.0, f"max {error.max():.3f} texels"


def test_eevee_compiles_the_pom_material(probe, tmp_path):
    """A material EEVEE fails to compile renders in its pink error shader; the UV probe has no blue at all."""
    from bumplab import compat
    from bumplab.bake.images import read_image

    bpy, obj = probe
    _probe_material(obj.active_material)
    assert _setup(bpy, technique='POM', steps=8, refine=2) == {'FINISHED'}
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.location = (0.0, 0.0, 2.0)  # looks down -Z at the plane
    scene = bpy.context.scene
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.engine = compat.eevee_engine_id()
    scene.eevee.taa_render_samples = 1
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.view_settings.view_transform = 'Standard'
    scene.render.filepath = str(tmp_path / "eevee.exr")
    bpy.ops.render.render(write_still=True)
    pixels = read_image(str(tmp_path / "eevee.exr"))
    assert np.abs(pixels[..., 2]).max() < 0.01
    assert pixels[..., :2].max() > 0.1  # and it drew the UVs, not black


# -- more hard cases ---------------------------------------------------------------------------------------------

def test_bump_with_height_scale_zero_shades_exactly_like_no_bump(addon):
    bpy = addon
    _height_image(bpy)
    flat = _plane(bpy, "Flat")
    plain = _bake_tangent_normals(bpy, flat)
    bumped = _plane(bpy, "Bumped")
    for other in bpy.context.selected_objects:
        other.select_set(other == bumped)
    assert _setup(bpy, technique='BUMP', height_scale=0.0) == {'FINISHED'}
    assert np.array_equal(_bake_tangent_normals(bpy, bumped), plain)


def test_displacement_with_height_scale_zero_moves_nothing(scene):
    bpy, obj, _material = scene
    _setup(bpy, technique='DISPLACEMENT', subdivision=2, height_scale=0.0, midlevel=0.3)
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    z = np.array([v.co.z for v in evaluated.data.vertices])
    assert len(z) == 25 and np.array_equal(z, np.zeros_like(z))


def test_parallax_converts_metres_to_uv_on_a_stretched_object(addon):
    """A 2 m x 1 m plane (object scale) maps one UV unit to 2 m along u: the shift along u halves."""
    from bumplab.bake.parallax import pom_uv
    from bumplab.blender.texel_density import uv_per_metre

    bpy = addon
    _height_image(bpy)
    obj = _plane(bpy)
    obj.scale = (2.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    assert uv_per_metre(obj, "UVMap") == pytest.approx((0.5, 1.0))
    baked, _per_metre = _bake_technique(bpy, obj, "POM", 60.0)
    reference = pom_uv(_heights(), _pixel_uvs(), np.array(_view(60.0)), SCALE, (0.5, 1.0), steps=32, refine=5)
    assert np.abs(baked - reference).max() * N <= 1.0


def test_one_material_on_two_selected_objects_is_set_up_once(scene):
    bpy, obj, material = scene
    twin = _plane(bpy, "Twin", material=False)
    twin.data.materials.append(material)
    obj.select_set(True)
    assert _setup(bpy, technique='BUMP') == {'FINISHED'}
    assert len([n for n in _bumplab_nodes(material) if n.bl_idname == "ShaderNodeBump"]) == 1
    assert _setup(bpy, technique='DISPLACEMENT', subdivision=1) == {'FINISHED'}
    assert [m.type for m in obj.modifiers] == [m.type for m in twin.modifiers] == ['SUBSURF', 'DISPLACE']


@pytest.mark.parametrize("selected, expected", [
    (["Plane", "Second"], ["Plane", "Second"]),  # the active one first
    ([], ["Plane"]),  # nothing selected: the active mesh
    (["Second"], ["Second"]),  # an active object left unselected is not acted on
])
def test_setup_clear_and_tangents_act_on_the_same_objects(scene, selected, expected):
    """Regression: the setup took the active and the selected objects, tangents the selected else the active."""
    bpy, obj, _material = scene
    from bumplab.blender.selection import target_meshes

    second = _plane(bpy, "Second")
    for candidate in (obj, second):
        candidate.select_set(candidate.name in selected)
    bpy.context.view_layer.objects.active = obj
    assert [o.name for o in target_meshes(bpy.context)] == expected
    assert _setup(bpy, technique='DISPLACEMENT', subdivision=1) == {'FINISHED'}
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}
    for candidate in (obj, second):
        acted = candidate.name in expected
        assert bool(len(candidate.modifiers)) == acted, candidate.name
        assert ("bumplab_tangent" in candidate.data.attributes) == acted, candidate.name
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert not any(len(candidate.modifiers) for candidate in (obj, second))


def test_clear_leaves_an_artist_node_named_like_bumplab_and_a_link_rewired_since(scene):
    bpy, _obj, material = scene
    tree = material.node_tree
    namesake = tree.nodes.new("ShaderNodeValue")
    namesake.name = "bumplab_mine"
    _setup(bpy, technique='BUMP')
    bsdf = tree.nodes["Principled BSDF"]
    rewired = tree.nodes.new("ShaderNodeNormalMap")
    rewired.name = "Rewired"
    tree.links.new(rewired.outputs["Normal"], bsdf.inputs["Normal"])  # the artist changes it after the setup
    bpy.ops.bumplab.clear_material()
    assert "bumplab_mine" in tree.nodes
    assert bsdf.inputs["Normal"].links[0].from_node.name == "Rewired"


def _render_setup(bpy, tmp_path, name):
    """A 16 px Cycles render of the plane under a low sun, from 45 degrees: relief shows as shading."""
    from mathutils import Vector

    scene = bpy.context.scene
    if scene.camera is None:
        view = _view(45.0, 0.0)
        camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        camera.data.type = 'ORTHO'
        camera.data.ortho_scale = 0.5
        camera.location = [3.0 * c for c in view]
        camera.rotation_euler = (-Vector(view)).to_track_quat('-Z', 'Y').to_euler()
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
        sun.rotation_euler = (math.radians(70.0), 0.0, math.radians(30.0))
        scene.collection.objects.link(camera)
        scene.collection.objects.link(sun)
        scene.camera = camera
        scene.render.engine = 'CYCLES'
        scene.cycles.device = 'CPU'
        scene.cycles.samples = 2
        scene.cycles.seed = 0
        scene.cycles.use_denoising = False
        scene.render.resolution_x = scene.render.resolution_y = 16
        scene.render.resolution_percentage = 100
        scene.render.image_settings.file_format = 'OPEN_EXR'
    return _render_exr(bpy, tmp_path / f"{name}.exr")


@pytest.mark.parametrize("technique,options", TECHNIQUES + [("NORMAL", {})],
                         ids=lambda v: v if isinstance(v, str) else "")
def test_every_technique_renders_in_cycles_and_changes_the_image(scene, tmp_path, technique, options):
    bpy, obj, material = scene
    tree = material.node_tree
    tree.nodes.remove(tree.nodes["Normal Map"])  # the artist's empty normal map would only add noise here
    tree.nodes["Artist Colour"].image = bpy.data.images["Height"]  # a pattern for parallax to shift
    plain = _render_setup(bpy, tmp_path, "plain")
    assert _setup(bpy, technique=technique, **options) == {'FINISHED'}
    if technique == 'DISPLACEMENT' and options.get("displacement_mode") == 'MATERIAL':
        obj.modifiers["bumplab_subdivision"].levels = 0  # the viewport level plays no part in Cycles
    image = _render_setup(bpy, tmp_path, technique)
    assert np.all(np.isfinite(image))
    assert np.abs(image - plain)[..., :3].mean() > 1e-3

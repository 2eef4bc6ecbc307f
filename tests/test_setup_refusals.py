"""Hostile input to the operators and the setup service: a one-line refusal that says what is wrong, and nothing
of the scene changed (issue 11, items 5, 9 and 10, and the operators' tracebacks).

Each test is named after what went wrong before it was fixed.
"""

import math

import numpy as np
import pytest

from test_materials import _artist_nodes, _height_image, _object_snapshot, _plane, _setup, _snapshot

TECHNIQUES = [("BUMP", {}), ("NORMAL", {}), ("PARALLAX", {}), ("POM", {"steps": 4, "refine": 1}),
              ("DISPLACEMENT", {}), ("DISPLACEMENT", {"displacement_mode": 'MATERIAL'})]


def _state(bpy, obj):
    """Everything a setup may change: the material's tree and keys, the object's modifiers and keys, the mesh's
    attributes and keys, and the datablocks BumpLab adds."""
    mesh = obj.data
    return (_snapshot(obj.active_material), _object_snapshot(obj), sorted(a.name for a in mesh.attributes),
            sorted(mesh.keys()), sorted(i.name for i in bpy.data.images), sorted(g.name for g in bpy.data.node_groups),
            sorted(t.name for t in bpy.data.textures))


def _refused(bpy, obj, match, call):
    before = _state(bpy, obj)
    with pytest.raises(RuntimeError, match=match) as raised:
        call()
    assert "Traceback" not in str(raised.value)
    assert _state(bpy, obj) == before
    return str(raised.value)


@pytest.fixture
def scene(addon):
    """The artist's plane with a BUMP setup already on it (something a refusal could overwrite), a good height
    image and one to spoil."""
    bpy = addon
    _height_image(bpy)
    _height_image(bpy, name="Spoiled")
    obj = _plane(bpy)
    _artist_nodes(obj.active_material)
    assert _setup(bpy, technique='BUMP') == {'FINISHED'}
    return bpy, obj


def _spoil(bpy, value):
    image = bpy.data.images["Spoiled"]
    pixels = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(pixels)
    pixels[4 * 5] = value  # one red value, row 0 of Blender's bottom-up rows
    image.pixels.foreach_set(pixels)
    return image


# -- item 5: non-finite heights, refused by every technique before anything changes -------------------------------

@pytest.mark.parametrize("value", [math.nan, math.inf])
@pytest.mark.parametrize("technique, options", TECHNIQUES)
def test_a_nan_or_infinite_height_pixel_was_accepted_or_refused_after_changes(scene, technique, options, value):
    """BUMP and DISPLACEMENT accepted them silently; NORMAL, PARALLAX and POM raised only while baking, after
    clearing the previous setup and (POM, PARALLAX) writing the tangent attributes and their key."""
    bpy, obj = scene
    _spoil(bpy, value)
    message = _refused(bpy, obj, "height image 'Spoiled' has 1 non-finite pixel",
                       lambda: _setup(bpy, technique=technique, height_image="Spoiled", **options))
    assert "row 31, column 5" in message


def test_the_planner_applying_a_plan_refuses_nan_heights_before_any_change(scene):
    bpy, obj = scene
    from bumplab.errors import SetupError
    from bumplab.planning.apply import apply_plan

    bpy.context.scene.bumplab.height_image = _spoil(bpy, math.nan)
    before = _state(bpy, obj)
    entry = {"object": obj.name, "technique": "POM", "params": {"steps": 4, "refine": 1},
             "material": obj.active_material.name}
    with pytest.raises(SetupError, match="non-finite"):
        apply_plan(bpy.context.scene, [entry])
    assert _state(bpy, obj) == before


# -- item 9: one rule per option; out of range is refused with the range, never clamped --------------------------

OUT_OF_RANGE = [
    ({"technique": 'BUMP', "height_scale": math.inf}, r"height_scale must be a number from -1e\+06 to 1e\+06 \(metres\), got inf"),
    ({"technique": 'BUMP', "height_scale": math.nan}, r"height_scale must be a number from -1e\+06 to 1e\+06 \(metres\), got nan"),
    ({"technique": 'DISPLACEMENT', "height_scale": -2e6}, r"height_scale must be a number from -1e\+06 to 1e\+06 \(metres\), got -2000000.0"),
    ({"technique": 'POM', "steps": 0}, "steps must be a whole number from 1 to 256, got 0"),
    ({"technique": 'POM', "steps": 1000}, "steps must be a whole number from 1 to 256, got 1000"),
    ({"technique": 'POM', "refine": 100}, "refine must be a whole number from 0 to 16, got 100"),
    ({"technique": 'DISPLACEMENT', "subdivision": -1}, "subdivision must be a whole number from 0 to 8, got -1"),
    ({"technique": 'DISPLACEMENT', "subdivision": 9}, "subdivision must be a whole number from 0 to 8, got 9"),
    ({"technique": 'DISPLACEMENT', "midlevel": math.inf}, "midlevel must be .* got inf"),
]


@pytest.mark.parametrize("options, message", OUT_OF_RANGE)
def test_an_out_of_range_setup_option_was_clamped_silently(scene, options, message):
    bpy, obj = scene
    _refused(bpy, obj, message, lambda: _setup(bpy, **options))


def test_an_out_of_range_scene_setting_is_refused_as_the_operator_argument_is(scene):
    bpy, obj = scene
    settings = bpy.context.scene.bumplab
    settings.height_image = bpy.data.images["Height"]
    settings.height_scale = math.inf
    assert settings.height_scale > 1e38  # what bpy stores for infinity
    _refused(bpy, obj, "height_scale must be .* got inf", lambda: bpy.ops.bumplab.setup_material())


def test_an_option_the_technique_does_not_read_is_not_checked(scene):
    bpy, obj = scene
    bpy.context.scene.bumplab.steps = 0  # POM's; BUMP ignores it
    assert _setup(bpy, technique='BUMP') == {'FINISHED'}


def test_a_negative_height_scale_is_a_valid_setup_that_inverts_the_relief(scene):
    bpy, obj = scene
    assert _setup(bpy, technique='DISPLACEMENT', height_scale=-0.05) == {'FINISHED'}
    displace = next(m for m in obj.modifiers if m.type == 'DISPLACE')
    assert displace.strength == pytest.approx(-0.05)


def _baked_normals(bpy, tmp_path, **options):
    from bumplab.bake.images import read_image

    assert bpy.ops.bumplab.bake_normal_map(height_image="Height", depth='FLOAT', output_dir=str(tmp_path) + "/",
                                           texel_size=(0.01, 0.01), **options) == {'FINISHED'}
    return read_image(tmp_path / "Height_normal.exr")


def test_bake_normal_map_with_a_negative_scale_baked_flat_while_the_cli_inverts(addon, tmp_path):
    """The bpy property's minimum clamped -0.02 to 0: a flat map and a success message. Now the operator
    inverts as `bumplab bake --scale -0.02` does (bake.normals at a negative scale)."""
    from bumplab.bake.normals import height_to_normal
    from bumplab.blender.images import image_height

    bpy = addon
    image = _height_image(bpy)
    up = _baked_normals(bpy, tmp_path, height_scale=0.02)
    down = _baked_normals(bpy, tmp_path, height_scale=-0.02)
    assert np.abs(up[..., :2]).max() > 0.1  # a real relief
    np.testing.assert_allclose(down[..., :2], -up[..., :2], atol=1e-6)
    cli = height_to_normal(image_height(image), texel_size=(0.01, 0.01), scale=-0.02, filter="sobel")
    np.testing.assert_allclose(down, cli, atol=1e-6)


@pytest.mark.parametrize("options, message", [
    ({"height_scale": math.inf}, "height_scale must be .* got inf"),
    ({"texel_size": (-0.01, 0.01)}, r"texel_size must be a positive number from 1e-09 to 1e\+06 \(metres\), got -0.0"),
    ({"texel_size": (1e-12, 1e-12)}, r"texel_size must be a positive number .* got (1e-12|9\.9+\d*e-13)"),
    ({"texel_size": (0.0, 0.01)}, "texel_size must be 0 in both components"),
])
def test_bake_normal_map_clamped_or_measured_an_impossible_option_silently(addon, tmp_path, options, message):
    bpy = addon
    _height_image(bpy)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.bumplab.bake_normal_map(height_image="Height", output_dir=str(tmp_path) + "/", **options)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("budget", [math.nan, 0.0, -1.0, math.inf])
def test_plan_effects_with_a_nan_or_impossible_budget_crashed_or_was_clamped(addon, budget):
    bpy = addon
    from bumplab.scenes import plan as plan_scenes

    plan_scenes.build("floor", bpy.context.scene)
    with pytest.raises(RuntimeError, match=r"budget_px must be a positive number from 0.01 to 1000 \(px\)") as raised:
        bpy.ops.bumplab.plan_effects(budget_px=budget)
    assert "Traceback" not in str(raised.value)


def test_compare_and_the_demo_scene_refuse_an_impossible_size(addon, tmp_path):
    bpy = addon
    from bumplab.commands import compare as compare_command

    scene, tile, _image, _scale, _cameras = compare_command._builtin_scene(tmp_path)
    view_layer = scene.view_layers[0]
    view_layer.objects.active = tile
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=tile, object=tile):
        with pytest.raises(RuntimeError, match="samples must be a whole number from 1 to 4096, got 0"):
            bpy.ops.bumplab.compare(samples=0)
        with pytest.raises(RuntimeError, match="resolution must be a whole number from 16 to 4096, got -5"):
            bpy.ops.bumplab.compare(resolution=-5)
    assert not (tmp_path / "compare").exists()
    with pytest.raises(RuntimeError, match="map_size must be a whole number from 16 to 8192, got 0"):
        bpy.ops.bumplab.build_demo_scene(map_size=0)


# -- item 10: broken mesh data is named as what it is ---------------------------------------------------------------

def _zero_scale(obj):
    obj.scale = (1.0, 0.0, 1.0)


def _nan_vertex(obj):
    obj.data.vertices[0].co = (math.nan, 0.0, 0.0)


def _nan_uv(obj):
    obj.data.uv_layers[0].data[0].uv = (math.nan, 0.5)


BROKEN = [(_zero_scale, "is scaled to zero along an axis"), (_nan_vertex, "NaN or infinite vertex positions"),
          (_nan_uv, "NaN or infinite UVs")]


@pytest.mark.parametrize("break_it, message", BROKEN)
@pytest.mark.parametrize("technique", ["BUMP", "POM", "DISPLACEMENT"])
def test_broken_mesh_data_was_reported_as_a_mesh_not_uv_unwrapped(scene, break_it, message, technique):
    bpy, obj = scene
    break_it(obj)
    bpy.context.view_layer.update()
    text = _refused(bpy, obj, message, lambda: _setup(bpy, technique=technique))
    assert "UV-unwrapped" not in text


@pytest.mark.parametrize("break_it, message", BROKEN)
def test_the_planner_planned_broken_mesh_data_as_none_with_success(addon, break_it, message):
    bpy = addon
    from bumplab.errors import PlanError
    from bumplab.planning.scene import plan_scene
    from bumplab.scenes import plan as plan_scenes

    scene, obj, _camera = plan_scenes.build("floor")
    break_it(obj)
    with pytest.raises(PlanError, match=f"object '{obj.name}' cannot be planned: .*{message}"):
        plan_scene(scene)


def test_a_mesh_without_uv_area_is_still_asked_whether_it_is_unwrapped(scene):
    bpy, obj = scene
    for corner in obj.data.uv_layers[0].data:
        corner.uv = (0.25, 0.25)
    _refused(bpy, obj, r"no face has any area in the UV map \(is the mesh UV-unwrapped\?\)",
             lambda: _setup(bpy, technique='BUMP'))


# -- tracebacks where one line belongs --------------------------------------------------------------------------

def _edit_mode(bpy, obj):
    import bmesh

    bpy.ops.object.mode_set(mode='EDIT')
    edit = bmesh.from_edit_mesh(obj.data)
    bmesh.ops.subdivide_edges(edit, edges=edit.edges[:], cuts=1)  # the mesh datablock is stale now
    bmesh.update_edit_mesh(obj.data)


def test_setup_and_plan_in_edit_mode_raised_a_foreach_get_length_mismatch(scene):
    bpy, obj = scene
    from bumplab.scenes import plan as plan_scenes

    plan_scenes.build("floor", bpy.context.scene)
    bpy.context.view_layer.objects.active = obj
    bpy.context.scene.bumplab.height_image = bpy.data.images["Height"]
    _edit_mode(bpy, obj)
    for operator, words in ((bpy.ops.bumplab.setup_material, "Switch to Object Mode to set up"),
                            (bpy.ops.bumplab.plan_effects, "Switch to Object Mode to plan")):
        assert not operator.poll()
        with pytest.raises(RuntimeError, match=words) as raised:
            operator()
        assert "Traceback" not in str(raised.value)


def test_the_services_refuse_a_mesh_in_edit_mode_instead_of_reading_stale_data(scene):
    bpy, obj = scene
    from bumplab.errors import PlanError, SetupError
    from bumplab.planning.scene import plan_scene
    from bumplab.scenes import plan as plan_scenes
    from bumplab.setup import techniques

    plan_scenes.build("floor", bpy.context.scene)
    bpy.context.scene.bumplab.height_image = bpy.data.images["Height"]
    bpy.context.view_layer.objects.active = obj
    _edit_mode(bpy, obj)
    with pytest.raises(SetupError, match=f"object '{obj.name}': its mesh is in Edit Mode"):
        techniques.validate([obj], 'BUMP', bpy.data.images["Height"], techniques.SetupOptions())
    with pytest.raises(PlanError, match="its mesh is in Edit Mode"):
        plan_scene(bpy.context.scene)


def test_compute_tangents_on_an_empty_mesh_with_a_uv_map_raised_a_key_error(addon):
    bpy = addon
    mesh = bpy.data.meshes.new("Empty")
    mesh.uv_layers.new(name="UVMap")
    obj = bpy.data.objects.new("Empty", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}  # nothing to compute: 0 corners
    assert len(mesh.attributes["bumplab_tangent"].data) == 0


def test_the_range_check_takes_numpy_numbers_and_refuses_what_is_no_number(blender):
    from bumplab.bake.options import OptionError
    from bumplab.props import check

    assert check("steps", np.int64(8)) == 8 and check("texel_size", (0.001, np.float32(0.002)))
    for value in (True, "8", None):
        with pytest.raises(OptionError, match="steps must be a whole number from 1 to 256"):
            check("steps", value if value is not None else (None,))

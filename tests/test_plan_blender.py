"""The planner on Blender scenes built in Python: the choice per scene, the hard cases, and that applying a plan
computes only what the chosen setups need (counted)."""

import math

import pytest


@pytest.fixture
def plan(addon):
    from bumplab.planning import scene as planning_scene
    from bumplab.scenes import plan as plan_scenes
    return addon, planning_scene, plan_scenes


def _only(entries):
    assert len(entries) == 1, entries
    return entries[0]


@pytest.mark.parametrize("kind, technique", [("far", "NORMAL"), ("floor", "POM"), ("silhouette", "DISPLACEMENT")])
def test_each_calibration_scene_gets_its_technique(plan, kind, technique):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build(kind)
    entry = _only(planning_scene.plan_scene(scene, 0.5))
    print(f"\n{kind}: {entry['technique']} {entry['params']} {entry['predicted_error_px']} px: {entry['reason']}")
    assert entry["object"] == obj.name and entry["technique"] == technique
    assert entry["predicted_error_px"] <= 0.5
    assert entry["worst"]["camera"] == camera.name


def test_a_one_quad_floor_with_every_corner_off_screen_is_seen(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("floor", bpy.context.scene)
    from bpy_extras.object_utils import world_to_camera_view
    bpy.context.view_layer.update()
    corners = [world_to_camera_view(scene, camera, obj.matrix_world @ v.co) for v in obj.data.vertices]
    assert len(obj.data.polygons) == 1
    assert all(c.z < 0.0 or not (0.0 <= c.x <= 1.0 and 0.0 <= c.y <= 1.0) for c in corners)
    assert _only(planning_scene.plan_scene(scene))["technique"] != "NONE"


def test_outlines_are_found_on_closed_meshes_and_none_on_a_floor_past_the_frame(plan):
    bpy, planning_scene, plan_scenes = plan
    import bmesh
    from bumplab.scenes.building import mesh_from_bmesh
    scene, floor, camera = plan_scenes.build("floor")
    assert _only(planning_scene.plan_scene(scene))["worst"]["silhouette_px"] == 0.0
    plan_scenes.add_height_object(scene, "Ball", mesh_from_bmesh("Ball", lambda bm: bmesh.ops.create_uvsphere(
        bm, u_segments=32, v_segments=16, radius=0.15, calc_uvs=True)), scale=0.01, location=(0.0, 0.6, 0.0))
    entry = next(e for e in planning_scene.plan_scene(scene) if e["object"] == "Ball")
    # The contour of a sphere moves by the whole projected height.
    assert entry["worst"]["silhouette_px"] == pytest.approx(entry["worst"]["raw_px"], rel=0.05)
    assert entry["technique"] == "DISPLACEMENT"


def test_an_object_outside_every_camera_gets_no_work(plan):
    bpy, planning_scene, plan_scenes = plan
    from bumplab.planning.apply import apply_plan
    scene, obj, camera = plan_scenes.build("silhouette")
    obj.location = (0.0, -30.0, 0.0)  # behind the camera
    entry = _only(planning_scene.plan_scene(scene))
    assert entry["technique"] == "NONE" and "no camera sees it" in entry["reason"]
    counts = apply_plan(scene, [entry])
    assert (counts["set_up"], counts["bakes"], counts["tangents"]) == (0, 0, 0)
    assert not any(m.name.startswith("bumplab_") for m in obj.modifiers)


NO_WORK = {
    "a height scale of zero": (lambda scene, obj: setattr(scene.bumplab, "height_scale", 0.0), "zero"),
    "hidden from rendering": (lambda scene, obj: setattr(obj, "hide_render", True), "hidden from rendering"),
    "no UV map": (lambda scene, obj: obj.data.uv_layers.remove(obj.data.uv_layers[0]), "no UV map"),
}


@pytest.mark.parametrize("case", list(NO_WORK))
def test_an_object_that_needs_no_technique_gets_none_and_says_why(plan, case):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("silhouette")
    change, words = NO_WORK[case]
    change(scene, obj)
    entry = _only(planning_scene.plan_scene(scene))
    assert entry["technique"] == "NONE" and words in entry["reason"]


def test_a_camera_inside_the_object_sees_it_from_inside(plan):
    bpy, planning_scene, plan_scenes = plan
    import bmesh
    from bumplab.scenes.building import mesh_from_bmesh
    scene, tile, camera = plan_scenes.build("far")
    scene.collection.objects.unlink(tile)
    room = bpy.data.objects.new("Room", mesh_from_bmesh("Room", lambda bm: (
        bmesh.ops.create_cube(bm, size=6.0, calc_uvs=True))))
    room.data.materials.append(tile.data.materials[0])
    scene.collection.objects.link(room)
    camera.location = (0.5, -1.0, 0.3)
    camera.data.lens = 20.0
    entry = _only(planning_scene.plan_scene(scene))
    print(f"\ninside: {entry['technique']} {entry['params']}: {entry['reason']}")
    assert entry["object"] == "Room" and entry["worst"]["inside"]
    assert entry["technique"] != "NONE" and "inside its bounds" in entry["reason"]


def test_an_orthographic_camera_plans_the_same_at_any_distance(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("silhouette")
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = 1.2
    first = _only(planning_scene.plan_scene(scene))
    camera.location = camera.location * 10.0
    camera.data.clip_end = 1000.0
    second = _only(planning_scene.plan_scene(scene))
    assert first["worst"]["px_per_m"] == pytest.approx(96 / 1.2)
    assert second["worst"]["px_per_m"] == pytest.approx(first["worst"]["px_per_m"])
    assert (first["technique"], first["params"]) == (second["technique"], second["params"])
    assert first["technique"] != "NONE"


def test_an_animated_camera_is_planned_for_its_worst_frame(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("far")
    assert _only(planning_scene.plan_scene(scene))["technique"] == "NORMAL"
    scene.frame_start, scene.frame_end = 1, 12
    far_location = camera.location.copy()
    camera.keyframe_insert("location", frame=1)
    camera.location = far_location * (4.0 / 40.0)  # 4 m away at frame 8
    camera.keyframe_insert("location", frame=8)
    camera.location = far_location
    camera.keyframe_insert("location", frame=12)
    entry = _only(planning_scene.plan_scene(scene))
    print(f"\nanimated: {entry['technique']} {entry['params']}: {entry['reason']}")
    assert entry["views"] == 12 and entry["worst"]["frame"] == 8
    assert entry["technique"] != "NORMAL" and "frame 8" in entry["reason"]
    assert scene.frame_current == 1  # put back


def test_markers_switch_the_camera_and_the_bound_one_decides(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, far_camera = plan_scenes.build("far")
    close = plan_scenes.add_camera(scene, "Close", (0.0, -0.6, 0.9), (0.0, 0.0, 0.0))
    scene.frame_start, scene.frame_end = 1, 6
    scene.timeline_markers.new("far", frame=1).camera = far_camera
    scene.timeline_markers.new("close", frame=4).camera = close
    assert planning_scene.camera_at(scene, 3) == far_camera and planning_scene.camera_at(scene, 5) == close
    entry = _only(planning_scene.plan_scene(scene))
    assert entry["worst"]["camera"] == "Close" and entry["technique"] != "NORMAL"


def test_a_scene_without_a_camera_is_an_error(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("far")
    bpy.data.objects.remove(camera)
    with pytest.raises(planning_scene.PlanError, match="no camera"):
        planning_scene.plan_scene(scene)


@pytest.fixture
def counted(plan, monkeypatch):
    """Counts of MikkTSpace runs and normal-map bakes, by wrapping the functions that do them."""
    from bumplab.bake import normals
    from bumplab.blender import tangents
    calls = {"mikktspace": 0, "bake": 0}

    def wrap(module, name, key):
        original = getattr(module, name)

        def counting(*args, **kwargs):
            calls[key] += 1
            return original(*args, **kwargs)
        monkeypatch.setattr(module, name, counting)
    wrap(tangents, "mikktspace", "mikktspace")
    wrap(normals, "height_to_normal", "bake")
    return plan, calls


def _mixed_scene(bpy, plan_scenes):
    """The floor scene plus a tile far down the camera's view (normal map) and one close up nearly edge-on
    (its outline moves: displacement), each with its own material."""
    from mathutils import Vector
    scene, floor, camera = plan_scenes.build("floor")
    bpy.context.view_layer.update()
    ahead = Vector((0.0, 1.2, -1.2 * math.tan(math.radians(35.0)))).normalized()
    for name, distance, tilt in (("Far Tile", 20.0, 55.0), ("Edge Tile", 1.0, -25.0)):
        plan_scenes.add_height_object(scene, name, plan_scenes.tile(name, 0.6 if distance < 5 else 1.0),
                                      location=camera.location + ahead * distance,
                                      rotation=(math.radians(tilt), 0.0, 0.0))
    return scene


def test_a_second_apply_on_an_unchanged_scene_computes_nothing(counted):
    (bpy, planning_scene, plan_scenes), calls = counted
    from bumplab.planning.apply import apply_plan
    scene = _mixed_scene(bpy, plan_scenes)
    entries = planning_scene.plan_scene(scene)
    techniques = {e["object"]: e["technique"] for e in entries}
    assert sorted(techniques.values()) == ["DISPLACEMENT", "NORMAL", "POM"]
    first = apply_plan(scene, entries)
    print(f"\n{techniques}\nfirst apply: {first}, calls {dict(calls)}")
    pom = [e["object"] for e in entries if e["technique"] == "POM"]
    assert pom and first["tangents"] == calls["mikktspace"] == len(pom)
    assert first["bakes"] == calls["bake"] >= 1
    for name, technique in techniques.items():
        obj = bpy.data.objects[name]
        has_tangents = "bumplab_tangent" in obj.data.attributes
        has_subdivision = any(m.type == 'SUBSURF' for m in obj.modifiers)
        assert has_tangents == (technique in ("PARALLAX", "POM")), name
        assert has_subdivision == (technique == "DISPLACEMENT"), name
    before = dict(calls)
    second = apply_plan(scene, planning_scene.plan_scene(scene))
    print(f"second apply: {second}")
    assert calls == before
    assert (second["bakes"], second["tangents"], second["set_up"]) == (0, 0, 0)
    assert second["unchanged"] == len(entries)


def test_a_changed_mesh_recomputes_its_tangents_once(counted):
    (bpy, planning_scene, plan_scenes), calls = counted
    from bumplab.planning.apply import apply_plan
    scene, floor, _ = plan_scenes.build("floor")
    apply_plan(scene, planning_scene.plan_scene(scene))
    assert calls["mikktspace"] == 1
    floor.data.vertices[0].co.z += 0.001
    floor.data.update()
    again = apply_plan(scene, planning_scene.plan_scene(scene))
    assert again["tangents"] == 1 and calls["mikktspace"] == 2


def test_setting_up_pom_twice_keeps_current_tangents(counted):
    (bpy, planning_scene, plan_scenes), calls = counted
    _, obj, _ = plan_scenes.build("floor", bpy.context.scene)  # the operator works on the context scene
    bpy.context.view_layer.objects.active = obj
    for _ in range(2):
        assert bpy.ops.bumplab.setup_material(technique='POM', steps=8) == {'FINISHED'}
    assert calls["mikktspace"] == 1 and calls["bake"] == 1


def test_apply_returns_the_bakes_and_tangent_computations_it_did(counted):
    """The counts are what `setup.techniques.apply` returns (no process-wide counters): a first POM setup bakes
    one map and computes one mesh's tangents; again on the unchanged object, nothing; two objects sharing a
    changed mesh compute it once."""
    (bpy, planning_scene, plan_scenes), calls = counted
    from bumplab.setup import techniques
    scene, floor, _ = plan_scenes.build("floor")
    image, options = scene.bumplab.height_image, techniques.SetupOptions(height_scale=0.02, steps=8)
    first = techniques.apply(techniques.validate([floor], 'POM', image, options))
    assert (first.objects, first.bakes, first.tangents) == (1, calls["bake"], calls["mikktspace"]) == (1, 1, 1)
    again = techniques.apply(techniques.validate([floor], 'POM', image, options))
    assert (again.bakes, again.tangents) == (0, 0) and (calls["bake"], calls["mikktspace"]) == (1, 1)
    twin = bpy.data.objects.new("Twin", floor.data)
    scene.collection.objects.link(twin)
    floor.data.vertices[0].co.z += 0.001
    shared = techniques.apply(techniques.validate([floor, twin], 'POM', image, options))
    assert (shared.objects, shared.tangents) == (2, 1) and calls["mikktspace"] == 2


def test_the_operator_stores_the_plan_for_the_panel(plan):
    bpy, planning_scene, plan_scenes = plan
    scene = bpy.context.scene
    plan_scenes.build("floor", scene)
    assert bpy.ops.bumplab.plan_effects(apply=True) == {'FINISHED'}
    entry = scene.bumplab.plan[0]
    assert entry.technique == "POM" and "steps" in entry.params and entry.reason
    assert entry.predicted_px <= scene.bumplab.plan_budget + 1e-6


def test_the_operator_says_why_it_cannot_run(plan):
    bpy, _, _ = plan
    assert not bpy.ops.bumplab.plan_effects.poll()
    with pytest.raises(RuntimeError, match="height image"):
        bpy.ops.bumplab.plan_effects()


def test_an_object_no_camera_sees_keeps_the_setup_of_the_material_it_shares(plan):
    """Regression: a NONE entry cleared the material it shares with a planned floor, wiping the floor's POM."""
    bpy, planning_scene, plan_scenes = plan
    from bumplab.planning.apply import apply_plan
    from bumplab.shading import material_setup
    scene, floor, camera = plan_scenes.build("floor")
    off = bpy.data.objects.new("Off Camera", plan_scenes.tile("Off Camera", 1.0))  # after the floor by name
    off.data.materials.append(floor.active_material)
    off.location = (0.0, -30.0, 0.5)  # behind the camera
    scene.collection.objects.link(off)
    entries = {e["object"]: e for e in planning_scene.plan_scene(scene)}
    assert entries[floor.name]["technique"] == "POM" and entries["Off Camera"]["technique"] == "NONE"
    assert f"keeps the setup of '{floor.name}'" in entries["Off Camera"]["reason"]
    first = apply_plan(scene, list(entries.values()))
    assert (first["set_up"], first["cleared"]) == (1, 0)
    assert floor.active_material.get(material_setup.TECHNIQUE_KEY) == "POM"
    second = apply_plan(scene, planning_scene.plan_scene(scene))
    assert (second["set_up"], second["cleared"], second["unchanged"]) == (0, 0, 2)
    assert floor.active_material.get(material_setup.TECHNIQUE_KEY) == "POM"
    # The NONE object's own modifiers still go.
    off.modifiers.new("bumplab_subdivision", 'SUBSURF')
    third = apply_plan(scene, planning_scene.plan_scene(scene))
    assert (third["set_up"], third["cleared"]) == (0, 1) and not len(off.modifiers)
    assert floor.active_material.get(material_setup.TECHNIQUE_KEY) == "POM"


def test_a_scene_whose_camera_is_unset_and_bound_by_no_marker_is_an_error(plan):
    """Regression: with scene.camera unset every object came out NONE, and --apply cleared every setup."""
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("floor")
    scene.camera = None
    with pytest.raises(planning_scene.PlanError, match="no active camera and no marker binds one"):
        planning_scene.plan_scene(scene)
    scene.timeline_markers.new("shot", frame=1).camera = camera
    assert _only(planning_scene.plan_scene(scene))["technique"] == "POM"


def test_the_progress_reaches_its_total_on_an_animated_range(plan):
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("far")
    scene.frame_start, scene.frame_end = 1, 5
    camera.keyframe_insert("location", frame=1)
    labels = []

    class Progress:
        def advance(self, label):
            labels.append(label)
    planning_scene.plan_scene(scene, progress=Progress())
    assert len(labels) == len(planning_scene.frames(scene, [obj])) == 5


def test_a_nan_height_pixel_is_an_error_naming_the_image(plan):
    """Regression: a NaN pixel crashed in model.height_stats with a ValueError."""
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("floor")
    image = scene.bumplab.height_image
    pixels = list(image.pixels[:8])
    pixels[0] = float("nan")
    image.pixels[:8] = pixels
    with pytest.raises(planning_scene.PlanError, match=f"height image '{image.name}'.*non-finite"):
        planning_scene.plan_scene(scene)


def test_a_camera_or_an_object_of_zero_scale_is_an_error_naming_it(plan):
    """Regression: a zero scale crashed in np.linalg.inv with a LinAlgError; then an object of zero scale was
    planned NONE with success, as if nothing were wrong with it."""
    bpy, planning_scene, plan_scenes = plan
    scene, obj, camera = plan_scenes.build("floor")
    obj.scale = (0.0, 0.0, 0.0)
    with pytest.raises(planning_scene.PlanError, match=f"object '{obj.name}' cannot be planned: the object is "
                                                       "scaled to zero"):
        planning_scene.plan_scene(scene)
    obj.scale = (1.0, 1.0, 1.0)
    camera.scale = (0.0, 0.0, 0.0)
    with pytest.raises(planning_scene.PlanError, match=f"camera '{camera.name}'"):
        planning_scene.plan_scene(scene)


def test_a_setup_error_on_a_later_object_leaves_the_scene_unchanged(plan):
    """Regression: objects were validated and set up one at a time, so the floor (first by name) got POM before
    the next object's error cancelled the plan."""
    bpy, planning_scene, plan_scenes = plan
    from bumplab.planning.apply import apply_plan
    from bumplab.planning.scene import PLAN_KEY
    from bumplab.shading import material_setup
    from bumplab.errors import SetupError
    scene, floor, camera = plan_scenes.build("floor")
    tile = plan_scenes.add_height_object(scene, "Far Tile", plan_scenes.tile("Far Tile", 1.0),
                                         location=(0.0, 16.0, -11.0), rotation=(0.96, 0.0, 0.0))
    tree = tile.active_material.node_tree
    for node in [n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED']:
        tree.nodes.remove(node)  # a normal map needs a Principled BSDF
    entries = planning_scene.plan_scene(scene)
    assert {e["object"]: e["technique"] for e in entries} == {floor.name: "POM", "Far Tile": "NORMAL"}
    before = floor.active_material.get(material_setup.TECHNIQUE_KEY)
    with pytest.raises(SetupError, match="Far Tile"):
        apply_plan(scene, entries)
    assert floor.active_material.get(material_setup.TECHNIQUE_KEY) == before != "POM"
    assert "bumplab_tangent" not in floor.data.attributes and PLAN_KEY not in floor


def test_a_changed_midlevel_sets_displacement_up_again(plan):
    """Regression: the apply key left out the midlevel, which the Displace modifier uses."""
    bpy, planning_scene, plan_scenes = plan
    from bumplab.planning.apply import apply_plan
    scene, obj, camera = plan_scenes.build("silhouette")
    entries = planning_scene.plan_scene(scene)
    assert _only(entries)["technique"] == "DISPLACEMENT"
    assert apply_plan(scene, entries)["set_up"] == 1
    assert apply_plan(scene, entries)["unchanged"] == 1
    scene.bumplab.midlevel = 0.5
    assert apply_plan(scene, entries)["set_up"] == 1
    assert next(m for m in obj.modifiers if m.type == 'DISPLACE').mid_level == pytest.approx(0.5)


def test_objects_sharing_a_mesh_compute_its_tangents_once(counted):
    (bpy, planning_scene, plan_scenes), calls = counted
    from bumplab.planning.apply import apply_plan
    scene, floor, camera = plan_scenes.build("floor")
    twin = bpy.data.objects.new("Twin", floor.data)  # a linked duplicate: same mesh, same material
    twin.location = (0.0, 0.0, -0.01)
    scene.collection.objects.link(twin)
    entries = planning_scene.plan_scene(scene)
    assert [e["technique"] for e in entries] == ["POM", "POM"]
    counts = apply_plan(scene, entries)
    assert counts["set_up"] == 2 and counts["tangents"] == calls["mikktspace"] == 1
    assert "bumplab_tangent" in floor.data.attributes


def test_a_material_reading_the_height_image_inside_a_node_group_is_planned(plan):
    bpy, planning_scene, plan_scenes = plan
    from bumplab import compat
    scene, obj, camera = plan_scenes.build("far")
    material = compat.new_node_material("Grouped")
    group = bpy.data.node_groups.new("Inner", 'ShaderNodeTree')
    group.nodes.new('ShaderNodeTexImage').image = scene.bumplab.height_image
    outer = bpy.data.node_groups.new("Outer", 'ShaderNodeTree')
    outer.nodes.new('ShaderNodeGroup').node_tree = group
    material.node_tree.nodes.new('ShaderNodeGroup').node_tree = outer
    obj.data.materials.clear()
    obj.data.materials.append(material)
    assert planning_scene.planned_objects(scene) == [obj]
    group.nodes.clear()
    assert planning_scene.planned_objects(scene) == []

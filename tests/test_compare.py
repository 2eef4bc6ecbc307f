"""The comparison against a true-displacement reference: the physics, not just the files.

One small run (64x48 pixels, 4 samples) on the built-in scene is shared by the tests of this module.
"""

import json

import pytest

RESOLUTION = (64, 48)
SAMPLES = 4


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    import bpy

    import bumplab
    from bumplab.commands import compare as compare_command
    from bumplab.comparison import runner
    from bumplab.blender.render import configure_render

    out = tmp_path_factory.mktemp("compare")
    bumplab.register()
    try:
        scene, obj, image, scale, cameras = compare_command._builtin_scene(out)
        configure_render(scene, samples=SAMPLES, resolution=RESOLUTION)

        def comparison():
            return runner.Comparison(scene, obj, image, scale, str(out), samples=SAMPLES, resolution=RESOLUTION,
                                     cameras=cameras)

        first = comparison()
        report_md = runner.run(first, quick=True, start_level=6, max_level=9, log=lambda *a: None)
        document = json.loads((out / "report.json").read_text())
        level = document["reference"]["subdivision"]
        reference = first.measure("DISPLACEMENT", {"subdivision": level})  # cached
        # The same reference setup rendered afresh into another cache.
        fresh = runner.Comparison(scene, obj, image, scale, str(out / "fresh"), samples=SAMPLES,
                                  resolution=RESOLUTION, cameras=cameras)
        rerendered = fresh.measure("DISPLACEMENT", {"subdivision": level})
        again = comparison()
        runner.run(again, quick=True, start_level=6, max_level=9, log=lambda *a: None)
        original_sweep = runner.sweep
        runner.sweep = lambda *a, **k: original_sweep(*a, **k) + [("POM", {"steps": 16, "refine": 5})]
        try:
            extended = comparison()
            runner.run(extended, quick=True, start_level=6, max_level=9, log=lambda *a: None)
        finally:
            runner.sweep = original_sweep
        data = {"out": out, "md": report_md, "doc": document, "reference": reference, "rerendered": rerendered,
                "again": again.rendered, "extended": extended.rendered, "views": list(cameras), "bpy": bpy}
    finally:
        bumplab.unregister()  # the tests read the results only; other tests register BumpLab themselves
    return data


def _rows(doc, technique, view):
    return [r for r in doc["results"] if r["technique"] == technique and r["view"] == view]


def test_report_files_and_schema(run):
    out, doc = run["out"], run["doc"]
    for name in ("report.json", "report.md", "contact_sheet.png", "accuracy_vs_time.png"):
        assert (out / name).stat().st_size > 0, name
    assert set(doc) == {"reference", "results", "machine", "blender"}
    keys = {"technique", "params", "prep_s", "render_s", "normal_err_mean_deg", "normal_err_p95_deg", "psnr_db",
            "mad", "silhouette_iou", "depth_err"}
    assert all(keys <= set(r) for r in doc["results"])
    assert {r["technique"] for r in doc["results"]} == {"BUMP", "NORMAL", "PARALLAX", "POM", "DISPLACEMENT"}
    assert "grazing" in run["views"]
    assert list((out / "thumbnails").glob("pom_*_grazing.png"))


def test_reference_level_was_checked_against_render_noise(run):
    ref = run["doc"]["reference"]
    assert ref["converged"]
    change, noise = ref["change_from_previous_level"], ref["render_noise"]
    assert change["normal_err_mean_deg"] <= noise["normal_err_mean_deg"] and change["mad"] <= noise["mad"]
    assert 6 < ref["subdivision"] <= 9


def test_reference_against_itself_is_error_free(run):
    from bumplab.bake.metrics import compare_passes

    for view in run["views"]:
        m = compare_passes(run["rerendered"]["views"][view], run["reference"]["views"][view])
        assert m["normal_err_mean_deg"] == 0.0 and m["mad"] == 0.0 and m["depth_err"] == 0.0
        assert m["silhouette_iou"] == 1.0 and m["psnr_db"] == float("inf")


def test_displacement_error_falls_as_subdivision_rises(run):
    for view in run["views"]:
        rows = sorted(_rows(run["doc"], "DISPLACEMENT", view), key=lambda r: r["params"]["subdivision"])
        errors = [r["normal_err_mean_deg"] for r in rows]
        assert len(errors) >= 3 and errors == sorted(errors, reverse=True), (view, errors)


def test_pom_beats_parallax_at_grazing_and_more_steps_do_not_hurt(run):
    pom = sorted(_rows(run["doc"], "POM", "grazing"), key=lambda r: r["params"]["steps"])
    parallax = _rows(run["doc"], "PARALLAX", "grazing")[0]
    noise = run["doc"]["reference"]["render_noise"]["normal_err_mean_deg"]
    assert all(r["normal_err_mean_deg"] < parallax["normal_err_mean_deg"] for r in pom)
    for fewer, more in zip(pom, pom[1:]):
        assert more["normal_err_mean_deg"] <= fewer["normal_err_mean_deg"] + noise


def test_bump_and_normal_miss_the_silhouette_that_fine_displacement_has(run):
    finest = max(_rows(run["doc"], "DISPLACEMENT", "grazing"), key=lambda r: r["params"]["subdivision"])
    for technique in ("BUMP", "NORMAL"):
        assert _rows(run["doc"], technique, "grazing")[0]["silhouette_iou"] < finest["silhouette_iou"]


def test_time_rises_with_each_cost_parameter(run):
    # The cheapest against the dearest setting: 4x the POM steps, 64x the faces of the reference mesh.
    def total(r):
        return r["prep_s"] + r["render_s"]
    pom = sorted(_rows(run["doc"], "POM", "front"), key=lambda r: r["params"]["steps"])
    coarsest = min(_rows(run["doc"], "DISPLACEMENT", "front"), key=lambda r: r["params"]["subdivision"])
    assert total(pom[-1]) > total(pom[0])
    assert run["doc"]["reference"]["subdivision"] - coarsest["params"]["subdivision"] >= 3
    assert total(run["reference"]) > total(coarsest)


def test_unchanged_setups_come_from_the_cache_and_a_new_one_renders_alone(run):
    assert run["again"] == 0
    assert run["extended"] == len(run["views"])


def test_the_sidebar_operator_writes_a_report(addon, tmp_path):
    bpy = addon
    from bumplab.commands import compare as compare_command

    scene, tile, image, scale, _cameras = compare_command._builtin_scene(tmp_path)
    scene.bumplab.output_dir = str(tmp_path) + "/"
    view_layer = scene.view_layers[0]
    view_layer.objects.active = tile
    # Headless there is no window, so the active object is passed as a window would give it.
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=tile, object=tile):
        assert bpy.ops.bumplab.compare.poll()
        assert bpy.ops.bumplab.compare(samples=1, resolution=32) == {'FINISHED'}
    assert (tmp_path / "compare" / "report.md").is_file()
    assert not any(n.get("bumplab") for m in bpy.data.materials if m.node_tree for n in m.node_tree.nodes), \
        "the comparison left BumpLab nodes behind"
    assert not [m for m in tile.modifiers if m.name.startswith("bumplab")]


def test_the_operator_explains_why_it_cannot_run(addon):
    bpy = addon
    mesh_object = bpy.data.objects.new("Lonely", bpy.data.meshes.new("Lonely"))
    bpy.context.scene.collection.objects.link(mesh_object)
    bpy.context.view_layer.objects.active = mesh_object
    assert not bpy.ops.bumplab.compare.poll()  # no height image, no camera

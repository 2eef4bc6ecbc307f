"""The comparison against a true-displacement reference: the physics, not just the files.

One small run (64x48 pixels, 4 samples) on the built-in scene is shared by the tests of this module.
"""

import json

import numpy as np
import pytest

RESOLUTION = (64, 48)
SAMPLES = 4


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    import bpy

    import bumplab
    from bumplab.commands import compare as compare_command
    from bumplab.comparison import runner
    from bumplab.comparison.render import configure_render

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
        yield {"out": out, "md": report_md, "doc": document, "reference": reference, "rerendered": rerendered,
               "again": again.rendered, "extended": extended.rendered, "views": list(cameras), "bpy": bpy}
    finally:
        bumplab.unregister()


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
    # The cheapest and the dearest setting of each cost parameter, several times apart in work.
    def total(r):
        return r["prep_s"] + r["render_s"]
    pom = sorted(_rows(run["doc"], "POM", "front"), key=lambda r: r["params"]["steps"])
    disp = sorted(_rows(run["doc"], "DISPLACEMENT", "front"), key=lambda r: r["params"]["subdivision"])
    assert total(pom[-1]) > total(pom[0])
    assert total(disp[-1]) > total(disp[0])


def test_unchanged_setups_come_from_the_cache_and_a_new_one_renders_alone(run):
    assert run["again"] == 0
    assert run["extended"] == len(run["views"])

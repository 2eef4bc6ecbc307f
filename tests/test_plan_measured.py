"""The planner checked against renders: on three scenes (a far tile, a grazing floor close up, a tile whose outline
shows) the chosen technique's measured error is within the budget and it costs less than the costlier
alternatives. Prints predicted against measured error; `-s` shows the table the README quotes.

Measured error: the 95th percentile of the texture shift against true displacement at subdivision level 9 (UV
probe renders) or the mean shift of the outline, whichever is larger (planning.measure). Cost: texture reads per
sample and triangles (`model.cost_proxy`), and where those trade against each other the fastest of 5 probe
renders (Cycles, CPU, 96x72 px, 4 samples), paid every frame; preparation (bakes, tangents, modifier
evaluation) is paid once, kept in the file, and printed but not compared.
"""

import pytest

BUDGET = 0.5
SAMPLES = 4
KINDS = {"far": "NORMAL", "floor": "POM", "silhouette": "DISPLACEMENT"}
ORDER = ("NORMAL", "PARALLAX", "POM", "DISPLACEMENT")


def _alternatives(entry):
    """Every technique with the parameters the model gives it for this budget (POM's steps, displacement's
    level); a displacement plan is also compared with two levels more."""
    predicted = entry["worst"]["predictions"]
    pom, level = predicted["POM"], predicted["DISPLACEMENT"]["subdivision"]
    setups = [("NORMAL", {}), ("PARALLAX", {}), ("POM", {"steps": pom["steps"], "refine": pom["refine"]}),
              ("DISPLACEMENT", {"subdivision": level})]
    if entry["technique"] == "DISPLACEMENT":
        setups.append(("DISPLACEMENT", {"subdivision": min(level + 2, 8)}))
    return setups


@pytest.fixture(scope="module")
def measured():
    import bpy

    import bumplab
    from bumplab.blender.render import configure_render
    from bumplab.planning import measure, scene as planning_scene
    from bumplab.scenes import plan as plan_scenes

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bumplab.register()
    results = {}
    try:
        for kind in KINDS:
            scene, obj, camera = plan_scenes.build(kind)
            configure_render(scene, samples=SAMPLES, resolution=plan_scenes.RESOLUTION)
            entry = planning_scene.plan_scene(scene, BUDGET)[0]
            measurement = measure.Measurement(scene, obj, camera, repeats=5)
            chosen = (entry["technique"], entry["params"])
            rows = [(chosen, measurement.measure(*chosen))]
            rows += [(setup, measurement.measure(*setup)) for setup in _alternatives(entry) if setup != chosen]
            obj.data.calc_loop_triangles()
            results[kind] = {"entry": entry, "rows": rows, "triangles": len(obj.data.loop_triangles)}
    finally:
        bumplab.unregister()
    _print_table(results)
    return results


def _print_table(results):
    print(f"\nbudget {BUDGET} px; predicted for the chosen technique, measured for each setup")
    print("| scene | technique | params | chosen | predicted px | measured px | texture px | outline px "
          "| prep s | render s (median) |")
    print("| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for kind, result in results.items():
        entry = result["entry"]
        for (technique, params), row in sorted(result["rows"], key=lambda r: ORDER.index(r[0][0])):
            is_chosen = (technique, params) == (entry["technique"], entry["params"])
            predicted = f"{entry['predicted_error_px']:.2f}" if is_chosen else ""
            print(f"| {kind} | {technique} | {params or ''} | {'yes' if is_chosen else ''} | {predicted} "
                  f"| {row['error_px']:.3f} | {row['texture_px']:.3f} | {row['silhouette_px']:.3f} "
                  f"| {row['prep_s']:.3f} | {row['render_s']:.3f} |")


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_plan_picks_the_expected_technique(measured, kind):
    assert measured[kind]["entry"]["technique"] == KINDS[kind]


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_chosen_technique_is_within_the_budget_when_rendered(measured, kind):
    entry = measured[kind]["entry"]
    chosen = measured[kind]["rows"][0][1]
    print(f"\n{kind}: {entry['technique']} {entry['params']} predicted {entry['predicted_error_px']:.3f} px, "
          f"measured {chosen['error_px']:.3f} px")
    assert entry["predicted_error_px"] <= BUDGET
    assert chosen["error_px"] <= BUDGET


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_chosen_technique_costs_less_than_the_costlier_ones(measured, kind):
    """Where one setup reads at least as many textures per sample and renders at least as many triangles, the
    deterministic proxy decides (render times of a few milliseconds at this size are noise); where they trade
    shading against geometry (POM against displacement), the fastest of 5 renders does."""
    from bumplab.planning.model import cost_proxy

    (chosen_setup, chosen), *others = measured[kind]["rows"]
    triangles = measured[kind]["triangles"]
    rank = ORDER.index(chosen_setup[0])
    mine = cost_proxy(*chosen_setup, triangles)
    costlier = [(setup, row) for setup, row in others if ORDER.index(setup[0]) > rank or
                (setup[0] == chosen_setup[0] == "DISPLACEMENT")]
    assert costlier or chosen_setup[0] == "DISPLACEMENT"
    for setup, row in costlier:
        theirs = cost_proxy(*setup, triangles)
        print(f"\n{kind}: {chosen_setup} {mine} renders in {chosen['render_min_s']:.3f} s against {setup} "
              f"{theirs} {row['render_min_s']:.3f} s")
        if theirs[0] >= mine[0] and theirs[1] >= mine[1]:
            assert theirs != mine
        else:
            assert chosen["render_min_s"] < row["render_min_s"], setup

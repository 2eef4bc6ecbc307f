"""`bumplab plan SCENE.blend`: a saved blend planned in a subprocess, as a pipeline would run it."""

import json
import subprocess
import sys

import pytest


def _bumplab(*args):
    script = "import sys\nfrom bumplab.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done


@pytest.fixture
def blend(addon, tmp_path):
    """The floor scene (POM) with a far tile (normal map) and an object behind the camera (nothing), saved."""
    bpy = addon
    from bumplab.scenes import plan as plan_scenes
    scene, floor, camera = plan_scenes.build("floor", bpy.context.scene)
    for name, location in (("Far Tile", (0.0, 16.0, -11.0)), ("Behind", (0.0, -30.0, 0.5))):
        plan_scenes.add_height_object(scene, name, plan_scenes.tile(name, 1.0), location=location,
                                      rotation=(0.96, 0.0, 0.0))  # facing the camera
    path = tmp_path / "plan.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def test_plan_json_lists_every_object_with_technique_params_reason_and_error(blend):
    done = _bumplab("plan", str(blend), "--budget-px", "0.5", "--json")
    entries = {e["object"]: e for e in json.loads(done.stdout)}  # stdout is the JSON and nothing else
    print("\n" + "\n".join(f"{n}: {e['technique']} {e['params']} {e['predicted_error_px']} - {e['reason']}"
                           for n, e in entries.items()))
    assert {n: e["technique"] for n, e in entries.items()} == {
        "BumpLab Plan floor": "POM", "Far Tile": "NORMAL", "Behind": "NONE"}
    for entry in entries.values():
        assert {"object", "technique", "params", "reason", "predicted_error_px"} <= set(entry)
        assert entry["reason"] and entry["predicted_error_px"] <= 0.5
    assert "no camera sees it" in entries["Behind"]["reason"]
    assert entries["BumpLab Plan floor"]["params"]["steps"] >= 4


def test_a_second_plan_apply_on_the_saved_file_bakes_nothing(blend):
    first = json.loads(_bumplab("plan", str(blend), "--apply", "--json").stdout)
    assert first["applied"]["set_up"] == 2 and first["applied"]["tangents"] == 1
    assert first["applied"]["bakes"] == 2
    second = json.loads(_bumplab("plan", str(blend), "--apply", "--json").stdout)
    print(f"\nfirst {first['applied']}\nsecond {second['applied']}")
    assert (second["applied"]["bakes"], second["applied"]["tangents"], second["applied"]["set_up"]) == (0, 0, 0)
    assert second["applied"]["unchanged"] == 3


def test_plan_prints_one_line_per_object(blend):
    lines = _bumplab("plan", str(blend)).stdout
    assert "BumpLab Plan floor: POM" in lines and "Far Tile: NORMAL" in lines and "Behind: NONE" in lines


def test_a_missing_file_is_a_bad_argument(tmp_path):
    from bumplab import cli
    assert cli.main(["plan", str(tmp_path / "missing.blend")]) == 2  # as `bumplab bake` with a missing input

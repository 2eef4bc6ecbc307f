"""`bumplab demo` and the demo-scene operator: the scene, the height map and a real Cycles preview."""

import numpy as np
import pytest


def test_demo_command_writes_height_scene_and_preview(blender, tmp_path, capfd):
    from bumplab import cli
    from bumplab.bake.images import read_height, read_image

    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--samples", "2", "--resolution", "64", "36",
                     "--map-size", "128", "--no-compare"]) == 0
    printed = capfd.readouterr().out  # the file descriptor: Blender's render log is written from C
    assert str(out / "preview.png") in printed
    assert "Fra:" not in printed  # regression: the preview's render log filled stdout
    preview = read_image(out / "preview.png")
    assert preview.shape[:2] == (36, 64)
    assert preview[..., :3].std() > 0.02, "the preview is flat: nothing rendered"
    height = read_height(out / "height.exr")
    assert height.shape == (128, 128) and height.max() > 0.5
    assert (out / "demo.blend").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["demo.blend", "height.exr", "preview.png"]


def test_operator_builds_one_demo_scene_and_rebuilds_in_place(addon, tmp_path):
    bpy = addon
    prefs_dir = str(tmp_path) + "/"
    from bumplab.preferences import _Defaults
    original = _Defaults.output_dir
    _Defaults.output_dir = prefs_dir
    try:
        for _ in range(2):
            assert bpy.ops.bumplab.build_demo_scene(map_size=64) == {'FINISHED'}
    finally:
        _Defaults.output_dir = original
    demo_scenes = [s for s in bpy.data.scenes if s.name.startswith("BumpLab Demo")]
    assert [s.name for s in demo_scenes] == ["BumpLab Demo"]
    scene = demo_scenes[0]
    assert {o.type for o in scene.objects} == {"MESH", "CAMERA", "LIGHT"}
    assert len([m for m in bpy.data.meshes if m.name.startswith("BumpLab Demo")]) == 2
    assert scene.bumplab.height_image is not None
    assert scene.bumplab.height_scale == pytest.approx(0.02)
    floor = scene.objects["BumpLab Demo Floor"]
    assert floor.data.uv_layers, "the floor needs UVs for its height map"
    uvs = np.empty(len(floor.data.loops) * 2, np.float32)
    floor.data.uv_layers[0].data.foreach_get("uv", uvs)
    assert np.ptp(uvs) == pytest.approx(1.0)

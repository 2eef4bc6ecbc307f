"""`bumplab bake --blend FILE`: the height images of BumpLab's setups in a blend file, baked beside it."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bumplab.bake.images import read_image, read_metadata, write_image
from bumplab.bake.normals import height_to_normal

VENV_BUMPLAB = Path(sys.prefix) / "bin" / "bumplab"


def _height_file(path, seed, shape=(32, 48)):
    rng = np.random.default_rng(seed)
    data = rng.random(shape + (1,)).astype(np.float32)
    write_image(path, data, depth="16")
    return read_image(path)[:, :, 0]  # what the file holds after 16-bit quantisation


def _plane(bpy, name, size, scale=1.0):
    import bmesh
    from bumplab import compat

    bm = bmesh.new()
    try:
        bm.loops.layers.uv.new("UVMap")
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=size / 2, calc_uvs=True)
        mesh = bpy.data.meshes.new(name)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.scale = (scale, scale, scale)
    bpy.context.scene.collection.objects.link(obj)
    mesh.materials.append(compat.new_node_material(name))
    return obj


def _set_up(bpy, obj, image, **options):
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert bpy.ops.bumplab.setup_material(height_image=image.name, **options) == {'FINISHED'}


@pytest.fixture
def blend_file(addon, tmp_path):
    """Rock: Bump from a file in a sub-folder (2 m plane); Wall: Displace modifier from a packed image on an
    object scaled by 2; Ghost: Bump from a generated image that has no file."""
    bpy = addon
    bpy.context.view_layer.update()
    (tmp_path / "textures").mkdir()
    rock_heights = _height_file(tmp_path / "textures" / "rock.png", seed=1)
    wall_heights = _height_file(tmp_path / "wall.png", seed=2)
    rock = bpy.data.images.load(str(tmp_path / "textures" / "rock.png"))
    wall = bpy.data.images.load(str(tmp_path / "wall.png"))
    wall.pack()
    (tmp_path / "wall.png").unlink()  # only the packed copy is left
    ghost = bpy.data.images.new("Ghost", 16, 16)
    _set_up(bpy, _plane(bpy, "Rock", 2.0), rock, technique='BUMP', height_scale=0.05)
    _set_up(bpy, _plane(bpy, "Wall", 1.0, scale=2.0), wall, technique='DISPLACEMENT', height_scale=0.1,
            displacement_mode='MODIFIER', subdivision=1)
    _set_up(bpy, _plane(bpy, "Ghost", 1.0), ghost, technique='BUMP', height_scale=0.02)
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path, {"rock": rock_heights, "wall": wall_heights}


def _bake_blend(*argv):
    done = subprocess.run([str(VENV_BUMPLAB), "bake", *map(str, argv)], capture_output=True, text=True,
                          timeout=300)
    return done.returncode, done.stdout, done.stderr


def test_every_setup_height_is_baked_beside_the_blend_at_its_scale_and_texel_size(blend_file):
    path, heights = blend_file
    code, out, err = _bake_blend("--blend", path, "--jobs", "1", "--filter", "central")
    assert code == 1, err  # the ghost image fails, the others are written
    assert out.strip().splitlines()[-1] == "2 baked, 0 skipped, 1 failed"
    assert "image 'Ghost'" in err and "generated image" in err and "material 'Ghost'" in err
    folder = path.parent
    assert sorted(p.name for p in folder.glob("*_normal*")) == ["rock_normal.png", "wall_normal.png"]

    rock = read_metadata(folder / "rock_normal.png")
    assert rock["scale"] == 0.05 and rock["filter"] == "central"
    np.testing.assert_allclose(rock["texel_size"], [2.0 / 48, 2.0 / 32], rtol=1e-6)  # a 2 m plane, 48 x 32 px
    expected = height_to_normal(heights["rock"], rock["texel_size"], 0.05, "central")
    np.testing.assert_allclose(read_image(folder / "rock_normal.png") * 2 - 1, expected, atol=3 / 65535)

    wall = read_metadata(folder / "wall_normal.png")
    assert wall["scale"] == 0.1  # the modifier's strength times the object's scale: metres again
    np.testing.assert_allclose(wall["texel_size"], [2.0 / 48, 2.0 / 32], rtol=1e-6)  # 1 m plane scaled by 2
    expected = height_to_normal(heights["wall"], wall["texel_size"], 0.1, "central")
    np.testing.assert_allclose(read_image(folder / "wall_normal.png") * 2 - 1, expected, atol=3 / 65535)
    assert not [p for p in folder.rglob("*") if p.name.startswith(".")]  # no scratch or temporaries left

    code, out, _ = _bake_blend("--blend", path, "--jobs", "1", "--filter", "central")
    assert code == 1 and out.strip().splitlines()[-1] == "0 baked, 2 skipped, 1 failed"


def test_the_command_line_scale_wins_and_output_can_go_elsewhere(blend_file, tmp_path):
    path, _ = blend_file
    out = tmp_path / "maps"
    code, stdout, err = _bake_blend("--blend", path, "-o", out, "--scale", "0.3", "--json", "--quiet")
    assert code == 1, err
    records = [json.loads(line) for line in stdout.splitlines()]
    assert records[-1] == {"summary": {"baked": 2, "skipped": 0, "failed": 1}}
    assert sorted(p.name for p in out.iterdir()) == ["rock_normal.png", "wall_normal.png"]
    assert all(read_metadata(p)["scale"] == 0.3 for p in out.iterdir())


def test_a_blend_without_bumplab_setups_is_a_usage_error(blender, tmp_path):
    path = tmp_path / "empty.blend"
    blender.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    code, _, err = _bake_blend("--blend", path)
    assert code == 2 and "no BumpLab material or modifier uses a height image" in err
    code, _, err = _bake_blend("--blend", tmp_path / "missing.blend")
    assert code == 2 and "no such blend file" in err
    (tmp_path / "broken.blend").write_bytes(b"not a blend file")
    code, _, err = _bake_blend("--blend", tmp_path / "broken.blend")
    assert code == 2 and "cannot open" in err

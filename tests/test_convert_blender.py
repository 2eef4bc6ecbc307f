"""Object-space normal maps for users: `bumplab.convert_normal_map`, `setup_material(technique='NORMAL',
space='OBJECT')` and `bumplab convert`, against Cycles as the oracle.

A converted map must render as its source renders: Cycles bakes NORMAL in object space of a material decoding the
source with the Normal Map node (TANGENT for a tangent-space source) and of one decoding the conversion (OBJECT),
and both must match. Suzanne is the mesh: there Cycles' render-triangle tangents and the quad tangents
`calc_tangents` uses part by about a degree, so a service that took the wrong ones (or the wrong normalisation on
5.3) fails here. 128² bakes, 1 sample.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab.bake.images import encode_normals, read_image, read_metadata, write_normal_map  # noqa: E402
from bumplab.bake.metrics import angle_between_deg  # noqa: E402
from test_spaces_blender import (SIZE, cycles_bake, front_facing, image, mesh_frames,  # noqa: E402
                                 object_space_map, tangent_space_map)

import tangent_corpus as corpus  # noqa: E402


def _report(what, angles):
    """The measured agreement (pytest -s shows it; the README quotes it)."""
    print(f"\n{what}: {angles.mean():.4f} mean, {np.percentile(angles, 95):.4f} p95, {angles.max():.3f} max degrees "
          f"over {angles.size} texels (Blender {bpy.app.version_string})")


def _pixels(img):
    out = np.empty(len(img.pixels), np.float32)
    img.pixels.foreach_get(out)
    return out.reshape(img.size[1], img.size[0], 4)[::-1, :, :3]


def _decoded(img):
    return _pixels(img) * 2.0 - 1.0


def _compared(obj):
    frames, arrays = mesh_frames(obj, tangents="render")
    return frames.inside & front_facing(frames, arrays)


def _suzanne():
    obj = corpus.suzanne()
    bpy.context.view_layer.objects.active = obj
    return obj


def test_tangent_to_object_renders_as_the_tangent_map_does_and_the_source_is_untouched(addon):
    obj = _suzanne()
    ts_map = tangent_space_map()
    source = image("rock_normal", encode_normals(ts_map))
    before = _pixels(source).copy()
    assert bpy.ops.bumplab.convert_normal_map(image="rock_normal", to='OBJECT', padding=4) == {'FINISHED'}
    converted = bpy.data.images["rock_normal_object"]
    assert converted != source and converted.packed_file is not None
    assert np.array_equal(_pixels(source), before)
    compared = _compared(obj)
    cycles, baked = cycles_bake(obj, ts_map, 'TANGENT', 'OBJECT')
    mask = compared & baked
    angles = angle_between_deg(_decoded(converted), cycles)[mask]
    _report("tangent -> object, Suzanne", angles)
    assert angles.mean() <= 0.05 and np.percentile(angles, 95) <= 0.1, (angles.mean(), angles.max())
    # The frames matter: the quad tangents Blender's own bake uses would be off by about a degree here.
    from bumplab.bake.spaces import tangent_to_object
    quads, _ = mesh_frames(obj, tangents="mikktspace")
    wrong = angle_between_deg(tangent_to_object(ts_map, quads), cycles)[mask]
    _report("tangent -> object with calc_tangents' quad tangents instead, Suzanne", wrong)
    assert wrong.mean() > 0.3
    # Padding: the texels beside an island hold its normals, the rest is flat.
    outside = ~mesh_frames(obj)[0].inside
    assert (np.abs(_decoded(converted)[outside] - (0, 0, 1)).max(axis=1) > 1e-3).any()


def test_object_to_tangent_renders_as_the_object_map_does(addon):
    obj = _suzanne()
    frames, arrays = mesh_frames(obj, tangents="render")
    os_map = object_space_map(frames, arrays)
    image("scan_os", encode_normals(os_map))
    assert bpy.ops.bumplab.convert_normal_map(image="scan_os", to='TANGENT') == {'FINISHED'}
    ts_map = _decoded(bpy.data.images["scan_os_tangent"])
    cycles, baked = cycles_bake(obj, ts_map, 'TANGENT', 'OBJECT')  # the converted map, rendered
    mask = _compared(obj) & baked
    angles = angle_between_deg(cycles, os_map)[mask]
    _report("object -> tangent, Suzanne", angles)
    assert angles.mean() <= 0.05 and np.percentile(angles, 95) <= 0.1, (angles.mean(), angles.max())


def test_a_conversion_never_writes_its_source_nor_an_image_it_did_not_make(addon, tmp_path):
    obj = _suzanne()
    ts_map = tangent_space_map()
    path = tmp_path / "rock_normal.png"
    write_normal_map(path, ts_map, depth="16")
    stored = path.read_bytes()
    source = bpy.data.images.load(str(path))
    source.colorspace_settings.is_data = True
    artists = image(os.path.splitext(source.name)[0] + "_object", np.zeros((4, 4, 3), np.float32))
    link = tmp_path / "same.png"
    link.symlink_to(path)
    with pytest.raises(RuntimeError, match="never overwrites"):
        bpy.ops.bumplab.convert_normal_map(image=source.name, to='OBJECT', filepath=str(link))
    assert path.read_bytes() == stored
    assert bpy.ops.bumplab.convert_normal_map(image=source.name, to='OBJECT',
                                              filepath=str(tmp_path / "rock_os.exr")) == {'FINISHED'}
    assert path.read_bytes() == stored and tuple(artists.size) == (4, 4)  # the artist's image left alone
    made = [i for i in bpy.data.images if i.name.startswith(artists.name) and i != artists]
    assert len(made) == 1 and tuple(made[0].size) == (SIZE, SIZE)
    written = read_image(tmp_path / "rock_os.exr")  # EXR holds the vectors themselves
    np.testing.assert_allclose(written, _decoded(made[0]), atol=2e-6)
    meta = read_metadata(tmp_path / "rock_os.exr")
    assert meta["to"] == "OBJECT" and meta["object"] == obj.name and meta["encoding"] == "raw"
    # Again: the image it made is updated, no third one.
    assert bpy.ops.bumplab.convert_normal_map(image=source.name, to='OBJECT') == {'FINISHED'}
    assert [i for i in bpy.data.images if i.name.startswith(artists.name) and i != artists] == made


def test_the_object_space_normal_setup_renders_as_the_tangent_space_one(addon):
    from test_materials import _height_image, _heights

    obj = _suzanne()
    obj.data.materials.append(_new_material())
    _height_image(bpy, _heights(SIZE) * 0.5)  # Suzanne's UVs give 5 m texels: a 30 m relief tilts ~10°
    cycles = {}
    for space in ('TANGENT', 'OBJECT'):
        assert bpy.ops.bumplab.setup_material(technique='NORMAL', height_image="Height", height_scale=60.0,
                                              space=space) == {'FINISHED'}
        decode = obj.active_material.node_tree.nodes["bumplab_normal_map_decode"]
        assert decode.space == space
        cycles[space] = _bake_material_normals(obj)
    converted = bpy.data.images[f"bumplab_normal {obj.active_material.name} object"]
    assert decode.inputs["Color"].links[0].from_node.image == converted
    mask = _compared(obj)
    angles = angle_between_deg(cycles['OBJECT'], cycles['TANGENT'])[mask]
    _report("NORMAL setup, object against tangent space, Suzanne", angles)
    assert angles.mean() <= 0.05, (angles.mean(), angles.max())
    assert angle_between_deg(cycles['TANGENT'], mesh_frames(obj)[0].normal)[mask].mean() > 2.0  # a real relief
    # Set up again on the same mesh: the map is current, nothing converted; after an edit of the mesh it is not.
    name = converted.name
    converted["untouched"] = 1
    for edit in (False, True):
        if edit:
            obj.data.vertices[0].co.z += 0.01
            obj.data.update()
        assert bpy.ops.bumplab.setup_material(technique='NORMAL', height_image="Height", height_scale=60.0,
                                              space='OBJECT') == {'FINISHED'}
        assert ("untouched" in bpy.data.images[name]) is not edit


def test_an_object_space_setup_refuses_a_material_shared_by_two_meshes(addon):
    from test_materials import _height_image

    _height_image(bpy)
    material = _new_material()
    first, second = corpus.uv_sphere(), corpus.suzanne()
    for obj in (first, second):
        obj.data.materials.append(material)
        obj.select_set(True)
    with pytest.raises(RuntimeError, match="different meshes"):
        bpy.ops.bumplab.setup_material(technique='NORMAL', height_image="Height", space='OBJECT')
    assert not any(n.get("bumplab") for n in material.node_tree.nodes)


def test_an_object_space_setup_on_a_mesh_mikktspace_refuses_changes_nothing(addon):
    from test_materials import _height_image, _plane

    _height_image(bpy)
    obj = _plane(bpy, segments=2)
    assert bpy.ops.bumplab.setup_material(technique='NORMAL', height_image="Height") == {'FINISHED'}
    before = sorted(n.name for n in obj.active_material.node_tree.nodes)
    obj.data.vertices[4].co.z = float("nan")
    obj.data.update()
    with pytest.raises(RuntimeError, match="NaN"):
        bpy.ops.bumplab.setup_material(technique='NORMAL', height_image="Height", space='OBJECT')
    assert sorted(n.name for n in obj.active_material.node_tree.nodes) == before  # the old setup is kept


def _new_material():
    from bumplab import compat
    return compat.new_node_material("Skin")


def _bake_material_normals(obj):
    """Cycles' NORMAL bake in object space of the object's own material (the shading normal it renders)."""
    from bumplab.blender.cycles_bake import bake_shading_normals

    return bake_shading_normals(obj, (SIZE, SIZE))[0]


# -- bumplab convert ----------------------------------------------------------------------------------------------

def _bumplab(*args):
    script = "import sys\nfrom bumplab.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture
def saved(blender, tmp_path):
    obj = corpus.uv_sphere()
    obj.name = "Rock"
    blend = tmp_path / "rock.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    ts_map = tangent_space_map()
    source = tmp_path / "rock_normal.png"
    write_normal_map(source, ts_map, depth="16")
    return blend, source, obj


def test_bumplab_convert_writes_the_map_for_the_mesh_and_back(saved, tmp_path):
    from bumplab.bake.spaces import object_to_tangent, tangent_to_object

    blend, source, obj = saved
    os_path, back_path = tmp_path / "rock_os.png", tmp_path / "rock_back.exr"
    done = _bumplab("convert", str(blend), str(source), "-o", str(os_path), "--object", "Rock", "--to", "object",
                    "--padding", "0")
    assert done.returncode == 0, done.stderr
    assert "object space on 'Rock'" in done.stdout and "read as colour" in done.stdout
    frames, _ = mesh_frames(obj, tangents="render", unit_normal=bpy.app.version >= (5, 3, 0))
    decoded = read_image(source) * 2.0 - 1.0
    expected = tangent_to_object(decoded, frames)
    written = read_image(os_path) * 2.0 - 1.0
    assert angle_between_deg(written, expected)[frames.inside].max() < 0.01  # 16-bit rounding
    assert _bumplab("convert", str(blend), str(os_path), "-o", str(back_path), "--object", "Rock", "--to",
                    "TANGENT").returncode == 0
    back = read_image(back_path)
    assert read_metadata(back_path)["source_encoding"] == "COLOUR"
    assert angle_between_deg(back, object_to_tangent(written, frames))[frames.inside].max() < 1e-3
    assert angle_between_deg(back, decoded)[frames.inside].mean() < 0.01  # there and back


def test_bumplab_convert_refuses_to_overwrite_its_input_or_the_blend_file(saved, tmp_path):
    blend, source, _ = saved
    stored, blend_bytes = source.read_bytes(), blend.read_bytes()
    (tmp_path / "same").symlink_to(tmp_path)
    for output in (tmp_path / "same" / source.name, blend):
        done = _bumplab("convert", str(blend), str(source), "-o", str(output), "--object", "Rock", "--to", "object")
        assert done.returncode == 2 and "choose another output" in done.stderr, done.stderr
    assert source.read_bytes() == stored and blend.read_bytes() == blend_bytes
    missing = _bumplab("convert", str(blend), str(source), "-o", str(tmp_path / "x.png"), "--object", "Nope",
                       "--to", "object")
    assert missing.returncode == 1 and "no mesh object named 'Nope'" in missing.stderr
    assert not (tmp_path / "x.png").exists()

"""bumplab.bake_normal_map and the Cycles backend, in bpy: datablocks, files, errors, Cycles parity."""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab.bake.images import read_image, read_metadata, write_image  # noqa: E402
from bumplab.bake.normals import height_to_normal  # noqa: E402
from bumplab.bake.texel_density import texel_size  # noqa: E402

SIZE = 128


@pytest.fixture
def operator(blender):
    """The operator class registered (unless the add-on already did), on an empty scene."""
    from bumplab.operators import bake_normal_map

    registered_here = not hasattr(bpy.types, "BUMPLAB_OT_bake_normal_map")
    if registered_here:
        bpy.utils.register_class(bake_normal_map.BUMPLAB_OT_bake_normal_map)
    yield bpy.ops.bumplab.bake_normal_map
    if registered_here:
        bpy.utils.unregister_class(bake_normal_map.BUMPLAB_OT_bake_normal_map)


def sample_height(size=SIZE):
    i, j = np.mgrid[0:size, 0:size].astype(np.float64)
    height = 0.5 + 0.25 * np.sin(2 * np.pi * 3 * j / size) * np.cos(2 * np.pi * 2 * i / size)
    height += 0.2 * np.exp(-((i - 0.45 * size) ** 2 + (j - 0.55 * size) ** 2) / (0.012 * size * size))
    return height.astype(np.float32)


def height_datablock(name, height):
    rows, cols = height.shape
    image = bpy.data.images.new(name, cols, rows, alpha=False, float_buffer=True, is_data=True)
    rgba = np.ones((rows, cols, 4), np.float32)
    rgba[..., :3] = height[::-1, :, None]
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    return image


def plane(size=2.0):
    bpy.ops.mesh.primitive_plane_add(size=size)
    return bpy.context.active_object


def cylinder(segments=64, rings=16, radius=0.5, length=2.0):
    """The open side of a smooth cylinder, UVs u = angle / 2π and v = z / length (uniform density)."""
    verts = [(radius * np.cos(2 * np.pi * s / segments), radius * np.sin(2 * np.pi * s / segments),
              length * r / rings) for r in range(rings + 1) for s in range(segments + 1)]
    faces = []
    for r in range(rings):
        for s in range(segments):
            a = r * (segments + 1) + s
            faces.append((a, a + 1, a + segments + 2, a + segments + 1))
    mesh = bpy.data.meshes.new("cylinder")
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    layer = mesh.uv_layers.new(name="UVMap")
    corner_verts = np.empty(len(mesh.loops), np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    uvs = np.stack([(corner_verts % (segments + 1)) / segments, (corner_verts // (segments + 1)) / rings], 1)
    layer.data.foreach_set("uv", uvs.astype(np.float32).ravel())
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))
    obj = bpy.data.objects.new("cylinder", mesh)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    return obj


def image_normals(image):
    width, height = image.size
    pixels = np.empty(width * height * 4, np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(height, width, 4)[::-1, :, :3] * 2 - 1


def angle_deg(a, b):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


# --- the operator ----------------------------------------------------------------------


def test_bakes_a_datablock_at_the_plane_texel_size(operator, tmp_path):
    plane(size=2.0)
    height = sample_height()
    height_datablock("bricks", height)
    assert operator(height_image="bricks", filter='SOBEL', height_scale=0.05, depth='FLOAT',
                    output_dir=str(tmp_path)) == {'FINISHED'}
    path = tmp_path / "bricks_normal.exr"
    assert os.listdir(tmp_path) == ["bricks_normal.exr"]
    expected = height_to_normal(height, (2.0 / SIZE, 2.0 / SIZE), 0.05, "sobel")
    np.testing.assert_allclose(read_image(path), expected, atol=1e-6)
    # The datablock holds n * 0.5 + 0.5 for the Normal Map node (the EXR holds raw normals),
    # packed so it survives saving the blend.
    result = bpy.data.images["bricks_normal"]
    assert result.colorspace_settings.is_data and result.packed_file is not None
    assert os.path.samefile(result["bumplab_file"], path)
    np.testing.assert_allclose(image_normals(result), expected, atol=1e-5)
    meta = read_metadata(path)
    assert meta["filter"] == "sobel" and meta["texel_size"] == pytest.approx([2.0 / SIZE] * 2)
    assert json.loads(result["bumplab_params"]) == meta


def test_16bit_result_loads_the_file(operator, tmp_path):
    plane(size=2.0)
    height = sample_height(64)
    height_datablock("png_height", height)
    operator(height_image="png_height", height_scale=0.05, depth='16', output_dir=str(tmp_path))
    result = bpy.data.images["png_height_normal"]
    assert result.source == 'FILE' and result.colorspace_settings.is_data
    assert os.path.samefile(bpy.path.abspath(result.filepath), tmp_path / "png_height_normal.png")
    expected = height_to_normal(height, (2.0 / 64, 2.0 / 64), 0.05, "sobel")
    np.testing.assert_allclose(image_normals(result), expected, atol=2.5 / 65535 * 2)


def test_switching_depth_keeps_one_datablock_and_its_users(operator, tmp_path):
    plane()
    height_datablock("switch", sample_height(32))
    operator(height_image="switch", depth='16', output_dir=str(tmp_path))
    from bumplab import compat

    material = compat.new_node_material("uses it")
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = bpy.data.images["switch_normal"]
    operator(height_image="switch", depth='HALF', output_dir=str(tmp_path))
    assert [i.name for i in bpy.data.images if i.name.startswith("switch_normal")] == ["switch_normal"]
    assert node.image == bpy.data.images["switch_normal"] and node.image.packed_file is not None
    operator(height_image="switch", depth='8', output_dir=str(tmp_path))
    assert node.image == bpy.data.images["switch_normal"] and node.image.packed_file is None


def test_rerun_reuses_the_datablock(operator, tmp_path):
    plane()
    height_datablock("h", sample_height(32))
    operator(height_image="h", height_scale=0.01, depth='16', output_dir=str(tmp_path))
    first = image_normals(bpy.data.images["h_normal"])
    count = len(bpy.data.images)
    operator(height_image="h", height_scale=0.1, depth='16', output_dir=str(tmp_path))
    assert len(bpy.data.images) == count
    second = image_normals(bpy.data.images["h_normal"])
    assert angle_deg(first, second).mean() > 1.0  # the pixels follow the new scale
    assert sorted(os.listdir(tmp_path)) == ["h_normal.png"]


def test_height_from_a_file_and_explicit_texel_size(operator, tmp_path):
    height = sample_height(48)
    source = tmp_path / "from_file.exr"
    write_image(source, height[:, :, None], depth="float")
    out = tmp_path / "out"
    assert operator(height_path=str(source), texel_size=(0.01, 0.02), height_scale=0.03, filter='CENTRAL',
                    convention='DIRECTX', depth='HALF', output_dir=str(out)) == {'FINISHED'}
    expected = height_to_normal(height, (0.01, 0.02), 0.03, "central", convention="DIRECTX")
    np.testing.assert_allclose(read_image(out / "from_file_normal.exr"), expected, atol=2e-3)
    assert "from_file_normal" in bpy.data.images


def test_without_a_mesh_the_map_covers_one_metre(operator, tmp_path):
    height = sample_height(32)
    height_datablock("lonely", height)
    operator(height_image="lonely", height_scale=0.02, depth='FLOAT', output_dir=str(tmp_path))
    expected = height_to_normal(height, (1 / 32, 1 / 32), 0.02, "sobel")
    np.testing.assert_allclose(read_image(tmp_path / "lonely_normal.exr"), expected, atol=1e-6)


def test_texel_size_follows_the_object_scale(operator, tmp_path):
    obj = plane(size=1.0)
    obj.scale = (3.0, 1.5, 1.0)
    bpy.context.view_layer.update()
    height = sample_height(32)
    height_datablock("scaled", height)
    operator(height_image="scaled", depth='FLOAT', output_dir=str(tmp_path))
    meta = read_metadata(tmp_path / "scaled_normal.exr")
    assert meta["texel_size"] == pytest.approx([3.0 / 32, 1.5 / 32])


def test_channel_of_a_datablock(operator, tmp_path):
    plane()
    height = sample_height(32)
    rgba = np.zeros((32, 32, 4), np.float32)
    rgba[..., 1] = height[::-1]  # only green holds the height
    rgba[..., 3] = 1
    image = bpy.data.images.new("green", 32, 32, float_buffer=True, is_data=True)
    image.pixels.foreach_set(rgba.ravel())
    operator(height_image="green", channel="G", depth='FLOAT', output_dir=str(tmp_path))
    expected = height_to_normal(height, (2 / 32, 2 / 32), 0.02, "sobel")
    np.testing.assert_allclose(read_image(tmp_path / "green_normal.exr"), expected, atol=1e-6)
    with pytest.raises(RuntimeError, match="no channel 'Q'"):
        operator(height_image="green", channel="Q", output_dir=str(tmp_path))


def test_cycles_backend_needs_a_mesh(operator, tmp_path):
    height_datablock("no_mesh", sample_height(16))
    with pytest.raises(RuntimeError, match="select a UV-mapped mesh"):
        operator(height_image="no_mesh", backend='CYCLES', output_dir=str(tmp_path))


def test_missing_image_is_an_error(operator, tmp_path):
    with pytest.raises(RuntimeError, match="No image named 'nothing'"):
        operator(height_image="nothing", output_dir=str(tmp_path))
    assert os.listdir(tmp_path) == []


def test_corrupt_file_is_an_error_naming_it(operator, tmp_path):
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(RuntimeError, match="broken.png"):
        operator(height_path=str(broken), output_dir=str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_nan_height_is_an_error_and_writes_nothing(operator, tmp_path):
    height = sample_height(16)
    height[3, 4] = np.nan
    source = tmp_path / "nan.exr"
    write_image(source, height[:, :, None], depth="float")
    with pytest.raises(RuntimeError, match="NaN"):
        operator(height_path=str(source), output_dir=str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()
    assert "nan_normal" not in bpy.data.images


def test_poll_explains_edit_mode(operator):
    plane()
    bpy.ops.object.mode_set(mode='EDIT')
    assert not operator.poll()
    bpy.ops.object.mode_set(mode='OBJECT')
    assert operator.poll()


def test_scene_settings_are_the_defaults(addon, tmp_path):
    from bumplab.operators import bake_normal_map

    registered_here = not hasattr(bpy.types, "BUMPLAB_OT_bake_normal_map")
    if registered_here:
        bpy.utils.register_class(bake_normal_map.BUMPLAB_OT_bake_normal_map)
    try:
        plane()
        height = sample_height(32)
        settings = bpy.context.scene.bumplab
        settings.height_image = height_datablock("scene_height", height)
        settings.height_scale = 0.07
        settings.filter = 'SCHARR'
        settings.depth = 'FLOAT'
        settings.wrap = False
        settings.output_dir = str(tmp_path)
        assert bpy.ops.bumplab.bake_normal_map() == {'FINISHED'}
        expected = height_to_normal(height, (2 / 32, 2 / 32), 0.07, "scharr", wrap=False)
        np.testing.assert_allclose(read_image(tmp_path / "scene_height_normal.exr"), expected, atol=1e-6)
        # An explicit argument still wins over the scene.
        bpy.ops.bumplab.bake_normal_map(filter='CENTRAL')
        assert read_metadata(tmp_path / "scene_height_normal.exr")["filter"] == "central"
    finally:
        if registered_here:
            bpy.utils.unregister_class(bake_normal_map.BUMPLAB_OT_bake_normal_map)


def test_the_deprecated_scale_still_bakes_at_that_scale_and_says_so(operator, tmp_path, capfd):
    """`scale=` was the operator's name for what every other entry point calls height_scale."""
    plane()
    height_datablock("old_name", sample_height(32))

    def baked_scale(**options):
        assert operator(height_image="old_name", depth='FLOAT', output_dir=str(tmp_path), **options) == {'FINISHED'}
        captured = capfd.readouterr()
        return read_metadata(tmp_path / "old_name_normal.exr")["scale"], captured.out + captured.err

    scale, printed = baked_scale(scale=0.05)
    assert scale == pytest.approx(0.05) and "'scale' is deprecated: pass 'height_scale'" in printed
    scale, printed = baked_scale(height_scale=0.03, scale=0.05)
    assert scale == pytest.approx(0.03) and "'scale' is deprecated and ignored" in printed
    scale, printed = baked_scale(height_scale=0.04)
    assert scale == pytest.approx(0.04) and "is deprecated" not in printed


# --- Cycles parity ---------------------------------------------------------------------


def mesh_texel_size(obj, resolution):
    """bake.texel_density on the mesh's loop triangles, read here independently of the operators."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    loops = np.empty(len(mesh.loop_triangles) * 3, np.int64)
    mesh.loop_triangles.foreach_get("loops", loops)
    corner_verts = np.empty(len(mesh.loops), np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    positions = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", positions)
    matrix = np.array(obj.matrix_world)
    world = positions.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    uvs = np.empty(len(mesh.loops) * 2)
    mesh.uv_layers[0].data.foreach_get("uv", uvs)
    corners = world[corner_verts[loops]].reshape(-1, 3, 3)
    return texel_size(corners, uvs.reshape(-1, 2)[loops].reshape(-1, 3, 2), resolution).texel_size


@pytest.mark.parametrize("make_mesh", [plane, cylinder], ids=["plane", "cylinder"])
@pytest.mark.parametrize("filter", ["central", "sobel"])
def test_cycles_and_numpy_agree(blender, make_mesh, filter):
    from bumplab.blender.cycles_bake import bake_tangent_normals

    obj = make_mesh()
    height = sample_height()
    scale = 0.1
    cycles = bake_tangent_normals(obj, height, scale)
    numpy_normals = height_to_normal(height, mesh_texel_size(obj, (SIZE, SIZE)), scale, filter)
    error = angle_deg(cycles, numpy_normals)
    print(f"\nCycles vs numpy {filter} on {obj.name}: mean {error.mean():.4f}°, "
          f"p99 {np.percentile(error, 99):.4f}°, max {error.max():.4f}°")
    assert error.mean() <= 1.0
    # Not trivially flat: the bump tilts normals by several degrees on average.
    assert angle_deg(numpy_normals, [0.0, 0.0, 1.0]).mean() > 5.0
    # And a sign error would show: flipping green breaks the agreement.
    flipped = numpy_normals * np.array([1.0, -1.0, 1.0], np.float32)
    assert angle_deg(cycles, flipped).mean() > 3.0


def test_cycles_bake_is_non_destructive(blender):
    from bumplab.blender.cycles_bake import bake_tangent_normals

    obj = plane()
    mine = bpy.data.materials.new("Mine")
    obj.data.materials.append(mine)
    scene = bpy.context.scene
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.cycles.samples = 77
    scene.render.bake.margin = 5
    before_materials = set(bpy.data.materials.keys())
    before_images = set(bpy.data.images.keys())
    bake_tangent_normals(obj, sample_height(16), 0.05)
    assert [slot.material for slot in obj.material_slots] == [mine]
    assert set(bpy.data.materials.keys()) == before_materials
    assert set(bpy.data.images.keys()) == before_images
    assert scene.render.engine == 'BLENDER_WORKBENCH'
    assert scene.cycles.samples == 77 and scene.render.bake.margin == 5


def test_cycles_bake_on_a_mesh_without_materials_leaves_none(blender):
    from bumplab.blender.cycles_bake import bake_tangent_normals

    obj = plane()
    bake_tangent_normals(obj, sample_height(16), 0.05)
    assert len(obj.material_slots) == 0 and len(obj.data.materials) == 0


def test_cycles_directx_negates_green(blender):
    from bumplab.blender.cycles_bake import bake_tangent_normals

    obj = plane()
    height = sample_height(32)
    gl = bake_tangent_normals(obj, height, 0.1)
    dx = bake_tangent_normals(obj, height, 0.1, convention="DIRECTX")
    np.testing.assert_array_equal(dx, gl * np.array([1, -1, 1], np.float32))


def test_cycles_backend_through_the_operator(operator, tmp_path):
    plane()
    height = sample_height(64)
    height_datablock("cyc", height)
    assert operator(height_image="cyc", backend='CYCLES', height_scale=0.1, depth='FLOAT',
                    output_dir=str(tmp_path)) == {'FINISHED'}
    baked = read_image(tmp_path / "cyc_normal.exr")
    error = angle_deg(baked, height_to_normal(height, (2 / 64, 2 / 64), 0.1, "central"))
    assert error.mean() <= 1.0
    assert read_metadata(tmp_path / "cyc_normal.exr")["backend"] == "CYCLES"


def test_cycles_needs_uvs(blender):
    from bumplab.blender.cycles_bake import bake_tangent_normals
    from bumplab.errors import CyclesBakeError

    mesh = bpy.data.meshes.new("no_uv")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("no_uv", mesh)
    bpy.context.collection.objects.link(obj)
    with pytest.raises(CyclesBakeError, match="no UV map"):
        bake_tangent_normals(obj, np.zeros((4, 4)), 0.1)

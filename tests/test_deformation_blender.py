"""comparison.deformation: what bending does to an object-space map and to a tangent-space one, against the
correctly bent detail (64² maps, Cycles bakes at 1 sample: about a second)."""

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


@pytest.fixture
def bent(addon):
    from bumplab.scenes import deformation as scene

    obj, bend, image = scene.build(bpy.context.scene, height_size=64)
    return obj, bend, image, scene.HEIGHT_SCALE


def test_the_reference_of_a_bend_is_its_frames_turn_and_of_no_bend_the_map_itself(blender):
    """The reference on frames with known answers: the same frame gives the map back; a frame turned rigidly by
    R gives R n; a frame stretched along u divides the slope along u by the stretch."""
    from bumplab.bake.spaces import rasterize_uv, texel_frames
    from bumplab.comparison.deformation import bent_reference

    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    quad = {"corner_verts": np.arange(4), "face_offsets": np.array([0, 4]),
            "corner_uvs": np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)}
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))

    def frames(points, corner_normals):
        raster = rasterize_uv(points, quad["corner_verts"], quad["face_offsets"], quad["corner_uvs"], (4, 4))
        return texel_frames(raster, corner_normals, np.tile([1.0, 0, 0], (4, 1)), np.ones(4))

    rest = frames(positions, normals)
    detail = np.broadcast_to(np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9]), (4, 4, 3))
    np.testing.assert_allclose(bent_reference(detail, rest, rest), detail, atol=1e-12)
    c, s = np.cos(0.7), np.sin(0.7)
    turn = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    turned = frames(positions @ turn.T, normals @ turn.T)
    np.testing.assert_allclose(bent_reference(detail, rest, turned), detail @ turn.T, atol=1e-12)
    stretched = frames(positions * [2.0, 1.0, 1.0], normals)
    expected = detail * [0.5, 1.0, 1.0]  # (-h_x, -h_y, 1) -> (-h_x / 2, -h_y, 1)
    np.testing.assert_allclose(bent_reference(detail, rest, stretched),
                               expected / np.linalg.norm(expected, axis=-1, keepdims=True), atol=1e-12)


def test_an_object_space_map_does_not_follow_a_bend_and_a_tangent_space_map_does(bent, tmp_path):
    from bumplab.comparison.deformation import measure, write_report

    obj, bend, image, scale = bent
    material = obj.active_material
    materials = len(bpy.data.materials)
    result = measure(obj, bend, image, scale, angles=(0.0, 90.0))
    rest, bent90 = result["rows"]
    assert rest["self_check_deg"] < 1e-6
    assert rest["tangent"]["mean"] < 0.05 and rest["object"]["mean"] < 0.05  # the same detail at rest
    assert result["detail_tilt_deg"]["p95"] > 10.0  # a detail that tilts the normal
    # The object-space map keeps its rest normals: it is off by as much as the bend turned the surface.
    assert bent90["frame_turn_mean_deg"] > 10.0
    assert abs(bent90["object"]["mean"] - bent90["frame_turn_mean_deg"]) < 0.15 * bent90["frame_turn_mean_deg"]
    # The tangent-space map turns with the surface; what is left comes from the stretch it cannot see.
    assert bent90["stretch_max"] > 1.1
    assert bent90["tangent"]["mean"] < 1.0 and bent90["tangent"]["mean"] < 0.1 * bent90["object"]["mean"]
    # Nothing of the comparison is left on the object.
    assert obj.active_material == material and len(bpy.data.materials) == materials
    assert bend.angle == 0.0 and not bend.show_render
    json_path, md_path = write_report(str(tmp_path), result)
    assert json.loads(open(json_path).read())["rows"][1]["bend_deg"] == 90.0
    assert "| 90° |" in open(md_path).read()

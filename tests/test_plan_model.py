"""The planner's error model and frustum clipping, without Blender."""

import math

import numpy as np
import pytest

from bumplab.bake.metrics import silhouette_shift_px, texture_shift_px
from bumplab.planning import frustum, model

VIEW = frustum.View(False, focal_px=100.0, width=100, height=80)


def _quad(size, depth, tilt_deg=0.0):
    """Two triangles of a square `size` wide, centred `depth` in front of the camera, tilted about X."""
    t = math.radians(tilt_deg)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * size / 2.0
    points = np.stack([corners[:, 0], corners[:, 1] * math.cos(t), -depth + corners[:, 1] * math.sin(t)], axis=1)
    normal = np.array([0.0, -math.sin(t), math.cos(t)])
    return points[[[0, 1, 2], [0, 2, 3]]], np.array([normal, normal])


HEIGHTS = model.HeightStats(amplitude_m=0.02, slope=0.05)


def test_a_quad_with_every_corner_off_screen_is_visible_and_covers_the_image():
    triangles, normals = _quad(100.0, 2.0)
    assert (np.abs(frustum.project(VIEW, triangles.reshape(-1, 3))) > 60).all()  # corners all off-screen
    polys, counts, _ = frustum.clip_polygons(VIEW, triangles)
    assert len(polys) == 2
    assert frustum.screen_area(VIEW, polys, counts).sum() == pytest.approx(100 * 80, rel=1e-9)
    stats = model.view_stats(VIEW, triangles, normals, HEIGHTS, texel_m=0.01, mean_edge_m=100.0)
    assert stats.visible


def test_triangles_behind_the_camera_or_beside_the_frustum_are_not_seen():
    behind, normals = _quad(1.0, -3.0)
    beside = behind + np.array([50.0, 0.0, -6.0])
    for triangles in (behind, beside):
        assert not model.view_stats(VIEW, triangles, normals, HEIGHTS, texel_m=0.01, mean_edge_m=1.0).visible


def test_a_triangle_crossing_the_near_plane_is_clipped_not_dropped():
    triangle = np.array([[[0.0, 0.0, 1.0], [0.2, 0.0, -2.0], [0.0, 0.2, -2.0]]])
    polys, counts, _ = frustum.clip_polygons(VIEW, triangle)
    assert len(polys) == 1 and counts[0] >= 4
    assert (polys[0, :counts[0], 2] <= -VIEW.clip_start + 1e-12).all()
    pixels = frustum.project(VIEW, polys[0, :counts[0]])
    assert (np.abs(pixels) <= np.array([50.0, 40.0]) + 1e-9).all()


def test_segments_are_clipped_to_the_image():
    a = np.array([[-10.0, 0.0, -1.0], [0.0, 5.0, -1.0]])
    b = np.array([[10.0, 0.0, -1.0], [0.0, 6.0, -1.0]])
    a2, b2, inside = frustum.clip_segments(VIEW, a, b)
    assert inside.tolist() == [True, False]
    assert frustum.project(VIEW, a2[0])[0] == pytest.approx(-50.0)
    assert frustum.project(VIEW, b2[0])[0] == pytest.approx(50.0)


def test_the_shift_of_the_height_follows_distance_and_angle():
    """raw ~ A * f / d * sin(theta): twice as far halves it, facing the camera there is none at the centre."""
    near = model.view_stats(VIEW, *_quad(0.1, 2.0, 60.0), HEIGHTS, texel_m=0.01, mean_edge_m=0.1)
    far = model.view_stats(VIEW, *_quad(0.1, 4.0, 60.0), HEIGHTS, texel_m=0.01, mean_edge_m=0.1)
    assert near.raw_px == pytest.approx(0.02 * 100 / 2.0 * math.sin(math.radians(60.0)), rel=0.1)
    assert far.raw_px == pytest.approx(near.raw_px / 2.0, rel=0.1)
    assert near.theta_p50_deg == pytest.approx(60.0, abs=3.0)
    assert near.height_px == pytest.approx(0.02 * near.px_per_m)


def test_an_orthographic_view_scales_the_same_at_every_distance():
    ortho = frustum.View(True, focal_px=50.0, width=100, height=80)
    near = model.view_stats(ortho, *_quad(0.5, 2.0, 45.0), HEIGHTS, texel_m=0.01, mean_edge_m=0.5)
    far = model.view_stats(ortho, *_quad(0.5, 40.0, 45.0), HEIGHTS, texel_m=0.01, mean_edge_m=0.5)
    assert near.px_per_m == far.px_per_m == 50.0
    assert near.raw_px == pytest.approx(far.raw_px) == pytest.approx(0.02 * 50.0 * math.sin(math.radians(45.0)))


def _stats(raw, silhouette=0.0, theta=60.0, frame=1, visible=True, edge_px=100.0):
    tan = math.tan(math.radians(theta))
    return model.ViewStats("cam", frame, visible, raw_px=raw, silhouette_px=silhouette,
                           parallax_px=model.CALIBRATION["parallax"] * raw * max(0.0, 1 - 1 / tan),
                           pom_limit_px=0.0, edge_px=edge_px, edge_texels=256.0)


def test_the_technique_gets_costlier_as_the_height_grows():
    order = [model.choose([_stats(raw, silhouette=raw / 10)], HEIGHTS, 0.5).technique
             for raw in (0.1, 0.5, 1.0, 4.0, 20.0, 200.0)]
    ranks = [model.TECHNIQUES.index(t) for t in order]
    assert ranks == sorted(ranks)
    assert order[0] == "NORMAL" and order[-1] == "DISPLACEMENT" and "POM" in order


def test_pom_steps_grow_with_the_parallax_and_stop_at_the_shader_limit():
    steps = [model.choose([_stats(raw, theta=75.0)], HEIGHTS, 0.5, max_steps=64).params["steps"]
             for raw in (2.0, 4.0, 8.0)]
    assert steps == sorted(steps) and steps[0] < steps[-1]
    capped = model.choose([_stats(30.0, theta=75.0)], HEIGHTS, 0.5, max_steps=16)
    assert capped.technique == "DISPLACEMENT"  # 16 steps cannot get 30 px under 0.5 px


def test_the_worst_frame_decides_and_is_named():
    chosen = model.choose([_stats(0.1, frame=1), _stats(6.0, frame=40), _stats(0.2, frame=80)], HEIGHTS, 0.5)
    assert chosen.technique == "POM"
    assert chosen.worst["frame"] == 40 and "frame 40" in chosen.reason


def test_no_view_sees_it_means_no_work():
    chosen = model.choose([_stats(5.0, visible=False)], HEIGHTS, 0.5)
    assert chosen.technique == "NONE" and "no camera sees it" in chosen.reason


def test_a_zero_height_needs_no_technique():
    flat = model.height_stats(np.random.default_rng(0).random((16, 16)), 0.0)
    assert flat.amplitude_m == 0.0
    chosen = model.choose([_stats(0.0)], flat, 0.5)
    assert chosen.technique == "NONE" and "zero" in chosen.reason


def test_a_visible_silhouette_needs_displacement_with_a_level_from_the_pixels():
    near = model.choose([_stats(3.0, silhouette=30.0, edge_px=400.0)], HEIGHTS, 0.5)
    far = model.choose([_stats(3.0, silhouette=30.0, edge_px=50.0)], HEIGHTS, 0.5)
    assert near.technique == far.technique == "DISPLACEMENT"
    assert near.params["subdivision"] > far.params["subdivision"]
    assert near.predicted_px <= 0.5


def test_displacement_stops_at_one_edge_per_texel():
    level, error = model.displacement_level([model.ViewStats("c", 1, True, raw_px=50.0, edge_px=1e5,
                                                             edge_texels=8.0)], 0.5)
    assert level == 3 and error > 0.5


def test_height_stats_measure_amplitude_and_slope():
    ramp = np.tile(np.linspace(0.0, 1.0, 101), (8, 1))
    stats = model.height_stats(ramp, 0.05)
    assert stats.amplitude_m == pytest.approx(0.05)
    assert stats.slope == pytest.approx(0.01, rel=1e-6)


def test_texture_shift_maps_uv_differences_to_pixels():
    rows, cols = np.mgrid[0:40, 0:50].astype(float)
    flat = np.stack([cols * 0.01, -rows * 0.02], axis=-1)  # 100 px per u, 50 px per v (rows go down)
    shifted = flat + np.array([0.03, 0.0])  # 3 px along x
    mask = np.ones((40, 50), bool)
    assert texture_shift_px(shifted, flat, flat, mask) == pytest.approx(3.0)
    assert texture_shift_px(flat + np.array([0.0, 0.04]), flat, flat, mask) == pytest.approx(2.0)
    assert texture_shift_px(flat, flat, flat, np.zeros_like(mask)) is None


def test_silhouette_shift_is_the_mean_outline_distance():
    reference = np.zeros((40, 40))
    reference[10:30, 10:30] = 1.0
    grown = np.zeros_like(reference)
    grown[9:31, 9:31] = 1.0
    assert silhouette_shift_px(grown, reference) == pytest.approx(84 / 76)  # ~1 px all round
    assert silhouette_shift_px(reference, reference) == 0.0
    assert silhouette_shift_px(np.ones((8, 8)), np.ones((8, 8))) == 0.0  # filling the image: no outline

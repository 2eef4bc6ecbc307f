"""bake.bump without Blender: Blinn's formula against exact normals of displaced surfaces, and its contract."""

import numpy as np
import pytest

from bumplab.bake.bump import BumpError, blinn_normal, bump_normals
from bumplab.bake.metrics import angle_between_deg
from bumplab.bake.spaces import rasterize_uv, texel_frames
from bumplab.bake.tangents import mikktspace


def test_plane_with_stretched_uvs_gives_the_exact_normal():
    # P = (a u, b v, 0), B(u, v): the surface z = B(x / a, y / b) has the normal (-B_u / a, -B_v / b, 1).
    rng = np.random.default_rng(3)
    a, b = 2.0, 0.5
    db_du, db_dv = rng.normal(size=(2, 50))
    normal = np.tile([0.0, 0.0, 1.0], (50, 1))
    got = blinn_normal(normal, np.tile([a, 0.0, 0.0], (50, 1)), np.tile([0.0, b, 0.0], (50, 1)), db_du, db_dv)
    exact = np.stack([-db_du / a, -db_dv / b, np.ones(50)], axis=1)
    assert angle_between_deg(got, exact).max() < 1e-4
    assert got.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)


def test_matches_the_displaced_surface_on_a_sphere():
    # A unit sphere in (longitude, latitude) displaced by eps * B along its normal: the true normal of
    # P + eps B n, by finite differences, agrees with Blinn's first-order normal to O(eps).
    lon, lat = np.meshgrid(np.linspace(0.3, 2.8, 7), np.linspace(-0.9, 0.9, 7))
    lon, lat = lon.ravel(), lat.ravel()

    def point(lo, la):
        return np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=-1)

    def height(lo, la):
        return np.sin(3 * lo) * np.cos(2 * la)

    eps, h = 1e-2, 1e-6
    p_u = (point(lon + h, lat) - point(lon - h, lat)) / (2 * h)
    p_v = (point(lon, lat + h) - point(lon, lat - h)) / (2 * h)
    b_u = eps * (height(lon + h, lat) - height(lon - h, lat)) / (2 * h)
    b_v = eps * (height(lon, lat + h) - height(lon, lat - h)) / (2 * h)

    def displaced(lo, la):
        return point(lo, la) * (1 + eps * height(lo, la))[:, None]

    true = np.cross((displaced(lon + h, lat) - displaced(lon - h, lat)),
                    (displaced(lon, lat + h) - displaced(lon, lat - h)))
    got = blinn_normal(point(lon, lat), p_u, p_v, b_u, b_v)
    undisplaced = angle_between_deg(point(lon, lat), true)
    error = angle_between_deg(got, true)
    assert undisplaced.mean() > 0.5  # the bump tilts the normal by a measurable amount
    assert error.max() < 0.03 * undisplaced.max()  # first order: relative error O(eps)


def test_does_not_depend_on_the_parametrisation():
    # Scaling u by 3 (P_u and B_u divide by 3), mirroring it (both change sign), or shearing (u, v) -> (u + v, v)
    # leaves the surface and its bump the same, and the normal too.
    rng = np.random.default_rng(4)
    n = rng.normal(size=(20, 3)) * 0.1 + [0.0, 0.0, 1.0]
    p_u = rng.normal(size=(20, 3)) * 0.2 + [1.0, 0.0, 0.0]
    p_v = rng.normal(size=(20, 3)) * 0.2 + [0.0, 1.0, 0.0]
    b_u, b_v = rng.normal(size=(2, 20)) * 0.3
    reference = blinn_normal(n, p_u, p_v, b_u, b_v)
    for scaled in (blinn_normal(n, p_u / 3, p_v, b_u / 3, b_v),
                   blinn_normal(n, -p_u, p_v, -b_u, b_v),
                   blinn_normal(n, p_u, p_v - p_u, b_u, b_v - b_u)):
        assert angle_between_deg(scaled, reference).max() < 1e-4


def test_mirrored_uvs_keep_the_side_of_the_normal_and_no_area_gives_the_normal():
    n = np.array([[0.0, 0.0, 1.0]])
    # u along -x: mirrored. A height rising along +u rises along -x, so the normal tilts towards +x.
    got = blinn_normal(n, [[-1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [0.5], [0.0])
    assert got[0, 2] > 0 and got[0, 0] > 0
    np.testing.assert_array_equal(blinn_normal(n, [[1.0, 0, 0]], [[2.0, 0, 0]], [0.5], [0.5]), n.astype(np.float32))


def test_non_finite_input_raises():
    with pytest.raises(BumpError, match="NaN"):
        blinn_normal([[0, 0, 1]], [[1, 0, 0]], [[0, 1, 0]], [np.nan], [0])
    with pytest.raises(BumpError, match="shape"):
        blinn_normal([[0, 0]], [[1, 0]], [[0, 1]], [0], [0])


def plane_frames(size, shape):
    """Frames of one quad of size (sx, sy) metres in z = 0 with the unit UV square on it."""
    sx, sy = size
    positions = np.array([[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0]], np.float32)
    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (4, 1))
    args = (positions, np.arange(4), np.array([0, 4]), normals, uvs)
    tangents, signs = mikktspace(*args)
    raster = rasterize_uv(positions, np.arange(4), np.array([0, 4]), uvs, shape)
    return texel_frames(raster, normals, tangents, signs)


def test_bump_normals_on_a_stretched_plane_are_in_world_units():
    # h = A sin(2 pi u) on a 2 m x 0.5 m plane: dz/dx = A 2 pi cos(2 pi u) / 2 (world units), not A 2 pi cos.
    rows, cols = 8, 64
    frames = plane_frames((2.0, 0.5), (rows, cols))
    u = (np.arange(cols) + 0.5) / cols
    amplitude = 0.05
    height = np.tile(np.sin(2 * np.pi * u), (rows, 1))
    got = bump_normals(height, frames, scale=amplitude, filter="spectral")
    slope = amplitude * 2 * np.pi * np.cos(2 * np.pi * u) / 2.0
    exact = np.stack([-slope, np.zeros(cols), np.ones(cols)], axis=1)
    assert angle_between_deg(got, np.broadcast_to(exact, got.shape)).max() < 1e-3
    texture_units = np.stack([-2.0 * slope, np.zeros(cols), np.ones(cols)], axis=1)
    assert angle_between_deg(got, np.broadcast_to(texture_units, got.shape)).max() > 5


def test_bump_normals_outside_islands_are_fill_and_shapes_are_checked():
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    uvs = np.array([[0, 0], [0.5, 0], [0.5, 1], [0, 1]], np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (4, 1))
    tangents, signs = mikktspace(positions, np.arange(4), [0, 4], normals, uvs)
    raster = rasterize_uv(positions, np.arange(4), [0, 4], uvs, (4, 8))
    frames = texel_frames(raster, normals, tangents, signs)
    got = bump_normals(np.zeros((4, 8)), frames, fill=(0, 2, 0))
    np.testing.assert_array_equal(got[:, 4:], np.broadcast_to([0, 1, 0], (4, 4, 3)))
    np.testing.assert_allclose(got[:, :4], np.broadcast_to([0, 0, 1], (4, 4, 3)), atol=1e-7)
    with pytest.raises(BumpError, match="shape"):
        bump_normals(np.zeros((4, 4)), frames)

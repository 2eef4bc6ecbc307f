"""bake.spaces without Blender: each clause of its contract on meshes with known answers."""

import numpy as np
import pytest

from bumplab.bake.metrics import angle_between_deg
from bumplab.bake.spaces import (SpaceError, object_to_tangent, pad_islands, rasterize_uv, render_tangents,
                                 tangent_to_object, texel_frames)
from bumplab.bake.tangents import mikktspace


def quad(size=(2.0, 1.0), uvs=((0, 0), (1, 0), (1, 1), (0, 1))):
    """One quad in the z = 0 plane, (size_x, size_y) metres, with the given corner UVs."""
    sx, sy = size
    positions = np.array([[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0]], np.float32)
    return {"positions": positions, "corner_verts": np.arange(4), "face_offsets": np.array([0, 4]),
            "corner_normals": np.tile(np.float32([0, 0, 1]), (4, 1)), "corner_uvs": np.array(uvs, np.float32)}


def raster_of(mesh, shape, corner_tris=None):
    return rasterize_uv(mesh["positions"], mesh["corner_verts"], mesh["face_offsets"], mesh["corner_uvs"], shape,
                        corner_tris=corner_tris)


def frames_of(mesh, shape, **kwargs):
    tangents, signs = mikktspace(**mesh)
    return texel_frames(raster_of(mesh, shape), mesh["corner_normals"], tangents, signs, **kwargs)


def texel_centre_uvs(rows, cols):
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([(c + 0.5) / cols, 1.0 - (r + 0.5) / rows], axis=-1)


def random_unit(rng, shape):
    v = rng.normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --------------------------------------------------------------------------------------------------
# Raster


def test_texel_centres_and_row_order():
    raster = raster_of(quad(), (6, 10))
    assert raster.inside.all()
    # Interpolated UVs are the texel centres: row 0 is v near 1 (the top), column 0 u near 0.
    np.testing.assert_allclose(raster.interpolate(quad()["corner_uvs"]), texel_centre_uvs(6, 10), atol=1e-6)
    np.testing.assert_allclose(raster.weights.sum(axis=2), 1.0, atol=1e-6)


def test_fan_split_and_render_triangles():
    mesh = quad()
    fan = raster_of(mesh, (8, 8))
    np.testing.assert_array_equal(fan.triangles, [[0, 1, 2], [0, 2, 3]])
    # Texel (0, 0) is top left: above the 0-2 diagonal, so in the second triangle of the fan.
    assert fan.triangle[0, 0] == 1 and fan.triangle[7, 7] == 0
    other = raster_of(mesh, (8, 8), corner_tris=[[0, 1, 3], [1, 2, 3]])
    assert other.triangle[0, 7] == 1 and other.triangle[7, 0] == 0


def test_shared_edges_leave_no_gaps_or_doubles():
    # A disk of 37 thin triangles around the centre of the map: every texel centre inside the polygon is
    # covered once, including the many centres that lie exactly on a shared edge.
    n = 37
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([0.5 + 0.4 * np.cos(angles), 0.5 + 0.4 * np.sin(angles)], axis=1)
    uvs = np.concatenate([[[0.5, 0.5]], ring])
    positions = np.concatenate([uvs, np.zeros((n + 1, 1))], axis=1)
    tris = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    corner_verts = tris.ravel()
    raster = rasterize_uv(positions, corner_verts, np.arange(0, 3 * n + 1, 3), uvs[corner_verts], (64, 64))
    centres = texel_centre_uvs(64, 64)
    radius = np.linalg.norm(centres - 0.5, axis=-1)
    # The polygon lies between the inscribed and the circumscribed circle.
    assert raster.inside[radius < 0.4 * np.cos(np.pi / n) - 1e-6].all()
    assert not raster.inside[radius > 0.4 + 1e-6].any()
    np.testing.assert_allclose(raster.interpolate(uvs[corner_verts]), np.where(raster.inside[..., None],
                                                                                 centres, 0.0), atol=1e-6)


def test_last_triangle_wins_on_overlap():
    mesh = quad()
    tris = [[0, 1, 2], [0, 2, 3], [0, 1, 2]]  # the first triangle again, last
    raster = raster_of(mesh, (8, 8), corner_tris=tris)
    assert raster.triangle[7, 7] == 2
    assert (raster.triangle[raster.inside] != 0).all()


def test_zero_uv_area_and_outside_the_unit_square_cover_nothing():
    flat_uv = quad(uvs=((0.1, 0.1), (0.5, 0.5), (0.9, 0.9), (0.3, 0.3)))
    assert not raster_of(flat_uv, (16, 16)).inside.any()
    shifted = quad(uvs=((1.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0)))  # the next tile: not wrapped
    assert not raster_of(shifted, (16, 16)).inside.any()
    half = quad(uvs=((0.5, 0.0), (1.5, 0.0), (1.5, 1.0), (0.5, 1.0)))
    assert raster_of(half, (16, 16)).inside[:, 8:].all() and not raster_of(half, (16, 16)).inside[:, :8].any()


def test_uv_jacobians_are_exact_for_an_affine_map():
    # u = 0.1 + 0.3 x + 0.1 y, v = 0.2 - 0.05 x + 0.4 y on a quad of 2 x 1 m: dP/du, dP/dv = inverse Jacobian.
    xy = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], np.float64)
    jacobian = np.array([[0.3, 0.1], [-0.05, 0.4]])
    uvs = np.array([0.1, 0.2]) + xy @ jacobian.T
    raster = raster_of(quad(uvs=uvs), (16, 16))
    inverse = np.linalg.inv(jacobian)
    for t in range(2):
        np.testing.assert_allclose(raster.dp_du[t, :2], inverse[:, 0], rtol=1e-5)
        np.testing.assert_allclose(raster.dp_dv[t, :2], inverse[:, 1], rtol=1e-5)
        assert raster.dp_du[t, 2] == raster.dp_dv[t, 2] == 0


# --------------------------------------------------------------------------------------------------
# Frames


def test_frames_interpolate_without_normalising():
    mesh = quad()
    tangents = np.array([[2, 0, 0], [2, 0, 0], [1, 0, 0], [1, 0, 0]], np.float32)
    normals = np.array([[0, 0, 1], [0, 0, 1], [0, 1, 1], [0, 1, 1]], np.float32)  # tilted, length sqrt 2
    raster = raster_of(mesh, (4, 4))
    frames = texel_frames(raster, normals, tangents, np.ones(4))
    v = raster.interpolate(mesh["corner_uvs"])[..., 1]  # tangent and normal vary linearly with v
    np.testing.assert_allclose(frames.tangent[..., 0], 2 - v, atol=1e-6)
    np.testing.assert_allclose(frames.normal[..., 1], v, atol=1e-6)
    unit = texel_frames(raster, normals, tangents, np.ones(4), unit_normal=True)
    np.testing.assert_allclose(np.linalg.norm(unit.normal, axis=2), 1.0, atol=1e-6)
    np.testing.assert_allclose(unit.tangent, frames.tangent)


def test_bitangent_is_right_handed_for_sign_plus_and_follows_the_sign():
    frames = frames_of(quad(), (4, 4))
    np.testing.assert_allclose(frames.bitangent(), np.broadcast_to([0, 1, 0], (4, 4, 3)), atol=1e-6)
    mirrored = frames_of(quad(uvs=((1, 0), (0, 0), (0, 1), (1, 1))), (4, 4))  # u runs along -x
    assert (mirrored.sign == -1).all()
    np.testing.assert_allclose(mirrored.tangent, np.broadcast_to([-1, 0, 0], (4, 4, 3)), atol=1e-6)
    np.testing.assert_allclose(mirrored.bitangent(), np.broadcast_to([0, 1, 0], (4, 4, 3)), atol=1e-6)


def test_render_tangents_run_mikktspace_on_the_triangles():
    # A non-planar quad whose MikkTSpace split (shorter UV diagonal 1-3) differs from the render fan (0-2).
    mesh = quad(uvs=((0, 0), (1, 0), (1.4, 1), (0, 0.6)))
    mesh["positions"][2, 2] = 0.7
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    tangents, signs = render_tangents(mesh["positions"], mesh["corner_verts"], mesh["corner_normals"],
                                      mesh["corner_uvs"], tris)
    corners = tris.ravel()
    expected_t, expected_s = mikktspace(mesh["positions"], corners, np.array([0, 3, 6]),
                                        mesh["corner_normals"][corners], mesh["corner_uvs"][corners])
    np.testing.assert_array_equal(tangents[corners], expected_t)
    np.testing.assert_array_equal(signs[corners], expected_s)
    quad_tangents, _ = mikktspace(**mesh)
    assert angle_between_deg(tangents, quad_tangents).max() > 1.0


# --------------------------------------------------------------------------------------------------
# Conversions


def test_identity_frame_decodes_as_is_and_directx_flips_green():
    frames = frames_of(quad(), (4, 4))
    rng = np.random.default_rng(1)
    ts = random_unit(rng, (4, 4))
    ts[..., 2] = np.abs(ts[..., 2])
    np.testing.assert_allclose(tangent_to_object(ts, frames), ts, atol=1e-6)
    flipped = ts * np.float32([1, -1, 1])
    np.testing.assert_allclose(tangent_to_object(flipped, frames, convention="DIRECTX"), ts, atol=1e-6)
    np.testing.assert_allclose(object_to_tangent(ts, frames, convention="directx"), flipped, atol=1e-6)


def test_decode_uses_the_unnormalised_frame():
    mesh = quad()
    raster = raster_of(mesh, (2, 2))
    tangents = np.tile(np.float32([2, 0, 0]), (4, 1))  # twice as long as the normal
    frames = texel_frames(raster, mesh["corner_normals"], tangents, np.ones(4))
    ts = np.broadcast_to(np.float32([0.6, 0.0, 0.8]), (2, 2, 3))
    # normalize(0.6 * 2 x + 0.8 z), not normalize(0.6 x + 0.8 z).
    expected = np.array([1.2, 0.0, 0.8]) / np.hypot(1.2, 0.8)
    np.testing.assert_allclose(tangent_to_object(ts, frames), np.broadcast_to(expected, (2, 2, 3)), atol=1e-6)


def test_object_to_tangent_inverts_any_frame_of_either_handedness():
    rng = np.random.default_rng(2)
    mesh = quad()
    raster = raster_of(mesh, (8, 8))
    # Skewed, unequal-length corner frames (as interpolation makes them), half of them left-handed.
    normals = random_unit(rng, (4,)) * 0.2 + np.float32([0, 0, 1])
    tangents = random_unit(rng, (4,)) * 0.3 + np.float32([1.5, 0, 0])
    for sign in (1.0, -1.0):
        frames = texel_frames(raster, normals, tangents, np.full(4, sign))
        os_map = random_unit(rng, (8, 8))
        ts = object_to_tangent(os_map, frames)
        np.testing.assert_allclose(np.linalg.norm(ts, axis=2), 1.0, atol=1e-6)
        assert angle_between_deg(tangent_to_object(ts, frames), os_map).max() < 1e-3
        ts_map = random_unit(rng, (8, 8))
        assert angle_between_deg(object_to_tangent(tangent_to_object(ts_map, frames), frames), ts_map).max() < 1e-3


def test_outside_texels_keep_fill_and_padding_dilates_n_texels():
    # The quad covers the left half of the map only.
    mesh = quad(uvs=((0, 0), (0.5, 0), (0.5, 1), (0, 1)))
    frames = frames_of(mesh, (4, 16))
    assert frames.inside[:, :8].all() and not frames.inside[:, 8:].any()
    ts = np.broadcast_to(np.float32([0.6, 0.0, 0.8]), (4, 16, 3))
    fill = (0.0, 1.0, 0.0)
    for padding in (0, 1, 3):
        os_map = tangent_to_object(ts, frames, padding=padding, fill=fill)
        np.testing.assert_allclose(os_map[:, 8:8 + padding], np.broadcast_to([0.6, 0, 0.8], (4, padding, 3)),
                                   atol=1e-6)
        np.testing.assert_array_equal(os_map[:, 8 + padding:], np.broadcast_to(fill, (4, 8 - padding, 3)))
    assert (object_to_tangent(ts, frames)[:, 8:] == (0, 0, 1)).all()


def test_padding_takes_the_nearest_island_and_stops_at_the_border():
    inside = np.zeros((7, 7), bool)
    inside[0, 0] = inside[6, 6] = True
    values = np.zeros((7, 7, 3), np.float32)
    values[..., 2] = 1
    values[0, 0] = (1, 0, 0)
    values[6, 6] = (0, 1, 0)
    padded = pad_islands(values, inside, 2)
    np.testing.assert_array_equal(padded[2, 2], (1, 0, 0))  # two diagonal steps from (0, 0)
    np.testing.assert_array_equal(padded[4, 4], (0, 1, 0))
    np.testing.assert_array_equal(padded[3, 3], (0, 0, 1))  # three steps from both: untouched
    np.testing.assert_array_equal(padded[0, 3], (0, 0, 1))
    # An edge neighbour wins over diagonal ones, and a texel between two islands gets their normalised mean.
    inside = np.zeros((1, 3), bool)
    inside[0, 0] = inside[0, 2] = True
    values = np.array([[[1, 0, 0], [0, 0, 1], [0, 1, 0]]], np.float32)
    np.testing.assert_allclose(pad_islands(values, inside, 1)[0, 1], [2 ** -0.5, 2 ** -0.5, 0], atol=1e-6)


@pytest.mark.parametrize("bad", [
    dict(padding=-1),
    dict(fill=(0, 0, 0)),
    dict(convention="METAL"),
])
def test_bad_options_raise(bad):
    frames = frames_of(quad(), (4, 4))
    with pytest.raises(SpaceError):
        tangent_to_object(np.zeros((4, 4, 3), np.float32), frames, **bad)


def test_bad_arrays_raise():
    frames = frames_of(quad(), (4, 4))
    with pytest.raises(SpaceError, match="shape"):
        object_to_tangent(np.zeros((4, 5, 3)), frames)
    nan_map = np.zeros((4, 4, 3))
    nan_map[1, 1, 0] = np.nan
    with pytest.raises(SpaceError, match="NaN"):
        object_to_tangent(nan_map, frames)
    mesh = quad()
    with pytest.raises(SpaceError, match="corner_verts"):
        rasterize_uv(mesh["positions"], [0, 1, 2, 9], mesh["face_offsets"], mesh["corner_uvs"], (4, 4))
    with pytest.raises(SpaceError, match="shape"):
        rasterize_uv(mesh["positions"], mesh["corner_verts"], mesh["face_offsets"], mesh["corner_uvs"], (0, 4))
    with pytest.raises(SpaceError, match="rows"):
        texel_frames(frames.raster, mesh["corner_normals"][:3], np.zeros((4, 3)), np.ones(4))


def test_degenerate_frames_fall_back_without_nan():
    # Zero corner tangents: the frame is singular. Encoding gives flat (0, 0, 1); decoding keeps the part along
    # the normal, and a map that has none falls back to the shading normal.
    mesh = quad()
    frames = texel_frames(raster_of(mesh, (2, 2)), mesh["corner_normals"], np.zeros((4, 3)), np.ones(4))
    tilted = np.broadcast_to(np.float32([0.6, 0.0, 0.8]), (2, 2, 3))
    np.testing.assert_array_equal(object_to_tangent(tilted, frames), np.broadcast_to([0, 0, 1], (2, 2, 3)))
    np.testing.assert_allclose(tangent_to_object(tilted, frames), np.broadcast_to([0, 0, 1], (2, 2, 3)), atol=1e-7)
    sideways = np.broadcast_to(np.float32([1.0, 0.0, 0.0]), (2, 2, 3))
    np.testing.assert_array_equal(tangent_to_object(sideways, frames), np.broadcast_to([0, 0, 1], (2, 2, 3)))

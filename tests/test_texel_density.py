"""bake/texel_density.py: texel size from UV layouts (no bpy)."""

import numpy as np
import pytest

from bumplab.bake.texel_density import MAX_RATIO, TexelDensityError, texel_size


def quad(origin, u_edge, v_edge, uv0=(0, 0), uv_size=(1, 1)):
    """Two triangles of a parallelogram and its UV rectangle."""
    o, a, b = (np.asarray(x, float) for x in (origin, u_edge, v_edge))
    p = [o, o + a, o + a + b, o + b]
    u0, v0 = uv0
    su, sv = uv_size
    t = [(u0, v0), (u0 + su, v0), (u0 + su, v0 + sv), (u0, v0 + sv)]
    corners = np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]])
    uvs = np.array([[t[0], t[1], t[2]], [t[0], t[2], t[3]]])
    return corners, uvs


def test_plane_gives_separate_u_and_v_sizes():
    corners, uvs = quad((0, 0, 0), (2, 0, 0), (0, 1, 0))
    result = texel_size(corners, uvs, (1024, 512))
    assert result.sx == pytest.approx(2 / 1024)
    assert result.sy == pytest.approx(1 / 512)
    assert result.texel_size == (result.sx, result.sy)
    assert result.ratio == pytest.approx(1.0) and result.warning is None
    assert (result.faces_used, result.faces_skipped) == (2, 0)


def test_rotation_translation_and_mirroring_do_not_matter():
    rotation = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])
    corners, uvs = quad((0, 0, 0), (2, 0, 0), (0, 1, 0))
    moved = corners @ rotation.T + np.array([5.0, -3.0, 7.0])
    mirrored = uvs.copy()
    mirrored[..., 0] = 1 - mirrored[..., 0]
    plain = texel_size(corners, uvs, (256, 256))
    for c, t in ((moved, uvs), (corners, mirrored)):
        result = texel_size(c, t, (256, 256))
        assert result.sx == pytest.approx(plain.sx) and result.sy == pytest.approx(plain.sy)


def test_uv_scale_changes_texel_size():
    corners, uvs = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), uv_size=(0.5, 0.25))
    result = texel_size(corners, uvs, (100, 100))
    assert result.sx == pytest.approx(1 / 50)
    assert result.sy == pytest.approx(1 / 25)


def test_sheared_uvs_use_the_jacobian_columns():
    # World square, UVs sheared: u = x + 0.5 y, v = y. Then ∂p/∂u = (1, 0, 0) and
    # ∂p/∂v = (−0.5, 1, 0): |∂p/∂v| = sqrt(1.25), not the edge length 1.
    corners = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    uvs = np.array([[[0, 0], [1, 0], [1.5, 1]], [[0, 0], [1.5, 1], [0.5, 1]]], float)
    result = texel_size(corners, uvs, (10, 10))
    assert result.sx == pytest.approx(0.1)
    assert result.sy == pytest.approx(np.sqrt(1.25) / 10)


def test_cylinder_side():
    radius, length, segments = 0.5, 2.0, 64
    angles = np.linspace(0, 2 * np.pi, segments + 1)
    corners, uvs = [], []
    for k in range(segments):
        a0, a1 = angles[k], angles[k + 1]
        p0 = np.array([radius * np.cos(a0), radius * np.sin(a0), 0.0])
        p1 = np.array([radius * np.cos(a1), radius * np.sin(a1), 0.0])
        up = np.array([0, 0, length])
        c, t = quad(p0, p1 - p0, up, uv0=(k / segments, 0), uv_size=(1 / segments, 1))
        corners.append(c)
        uvs.append(t)
    result = texel_size(np.concatenate(corners), np.concatenate(uvs), (2048, 512))
    # Chords are a hair shorter than the arc: 2·N·r·sin(π/N) around.
    circumference = 2 * segments * radius * np.sin(np.pi / segments)
    assert result.sx == pytest.approx(circumference / 2048, rel=1e-9)
    assert result.sy == pytest.approx(length / 512)
    assert result.warning is None


def test_zero_uv_area_faces_are_skipped():
    corners, uvs = quad((0, 0, 0), (1, 0, 0), (0, 1, 0))
    collapsed_uvs = np.zeros((3, 3, 2))  # UVs all at one point
    line_uvs = np.array([[[0, 0], [0.5, 0.5], [1, 1]]] * 2, float)  # collinear
    big = np.array([[[0, 0, 0], [100, 0, 0], [0, 100, 0]]] * 5, float)
    result = texel_size(np.concatenate([corners, big[:3], big[:2]]),
                        np.concatenate([uvs, collapsed_uvs, line_uvs]), (64, 64))
    assert result.sx == pytest.approx(1 / 64) and result.sy == pytest.approx(1 / 64)
    assert (result.faces_used, result.faces_skipped) == (2, 5)


def test_zero_world_area_faces_are_skipped():
    corners, uvs = quad((0, 0, 0), (1, 0, 0), (0, 1, 0))
    flat = np.zeros((1, 3, 3))
    result = texel_size(np.concatenate([corners, flat]), np.concatenate([uvs, uvs[:1]]), (8, 8))
    assert result.faces_skipped == 1 and result.sx == pytest.approx(1 / 8)


def test_varying_density_warns():
    a_c, a_t = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), uv0=(0, 0), uv_size=(0.5, 0.5))
    b_c, b_t = quad((2, 0, 0), (1, 0, 0), (0, 1, 0), uv0=(0.5, 0.5), uv_size=(0.5 / 3, 0.5 / 3))
    result = texel_size(np.concatenate([a_c, b_c]), np.concatenate([a_t, b_t]), (512, 512))
    assert result.ratio == pytest.approx(3.0)
    assert result.warning is not None and "3.0x" in result.warning


def test_mild_variation_does_not_warn():
    a_c, a_t = quad((0, 0, 0), (1, 0, 0), (0, 1, 0), uv0=(0, 0), uv_size=(0.5, 0.5))
    b_c, b_t = quad((2, 0, 0), (1, 0, 0), (0, 1, 0), uv0=(0.5, 0.5), uv_size=(0.5 / 1.5, 0.5 / 1.5))
    result = texel_size(np.concatenate([a_c, b_c]), np.concatenate([a_t, b_t]), (512, 512))
    assert result.ratio == pytest.approx(1.5) and result.ratio < MAX_RATIO
    assert result.warning is None


def test_median_ignores_a_few_odd_faces():
    corners, uvs = [], []
    for k in range(50):
        c, t = quad((k, 0, 0), (1, 0, 0), (0, 1, 0), uv0=(k / 50, 0), uv_size=(1 / 50, 1 / 50))
        corners.append(c)
        uvs.append(t)
    odd_c, odd_t = quad((0, 5, 0), (1, 0, 0), (0, 1, 0), uv0=(0, 0.5), uv_size=(1e-3, 1e-3))
    result = texel_size(np.concatenate(corners + [odd_c]), np.concatenate(uvs + [odd_t]), (100, 100))
    assert result.sx == pytest.approx(0.5) and result.sy == pytest.approx(0.5)
    assert result.warning is None  # one face in 51 is below the 2% tail


@pytest.mark.parametrize(
    "corners, uvs, resolution, match",
    [
        (np.zeros((0, 3, 3)), np.zeros((0, 3, 2)), (8, 8), "no faces"),
        (np.zeros((2, 3, 3)), np.zeros((2, 3, 2)), (8, 8), "UV-unwrapped"),
        (np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), (8, 8), "uvs must be"),
        (np.zeros((2, 4, 3)), np.zeros((2, 4, 2)), (8, 8), "corners must be"),
        (np.zeros((2, 3, 3)), np.zeros((2, 3, 2)), (0, 8), "resolution"),
    ],
)
def test_bad_input_raises(corners, uvs, resolution, match):
    with pytest.raises(TexelDensityError, match=match):
        texel_size(corners, uvs, resolution)


def _one_triangle():
    return np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float), np.array([[[0, 0], [1, 0], [0, 1]]], float)


@pytest.mark.parametrize("spoil, match", [
    (lambda c, t: c.__setitem__((0, 1, 0), np.nan), "1 of 1 triangles have NaN or infinite vertex positions"),
    (lambda c, t: t.__setitem__((0, 2, 1), np.inf), "1 of 1 triangles have NaN or infinite UVs"),
    (lambda c, t: c.__setitem__((0, 2), c[0, 1]), r"no face has any area in the world"),
])
def test_nan_corners_nan_uvs_and_flat_faces_were_all_asked_whether_the_mesh_is_unwrapped(spoil, match):
    corners, uvs = _one_triangle()
    spoil(corners, uvs)
    with pytest.raises(TexelDensityError, match=match) as raised:
        texel_size(corners, uvs, (8, 8))
    assert "UV-unwrapped" not in str(raised.value)

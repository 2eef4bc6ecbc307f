"""The numpy parallax / POM reference: each clause of the contract in bake/parallax.py (no bpy)."""

import numpy as np
import pytest

from bumplab.bake.parallax import (POM_MAX_ANGLE, ParallaxError, parallax_uv, pom_uv, sample_bilinear,
                                   uv_shift_per_metre)


def _view(angle_deg, azimuth_deg=0.0):
    a, b = np.radians(angle_deg), np.radians(azimuth_deg)
    return np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)])


def test_texel_centres_return_the_texel_and_row_zero_is_the_top():
    height = np.arange(12, dtype=float).reshape(3, 4)
    u = (np.arange(4) + 0.5) / 4
    v = 1.0 - (np.arange(3) + 0.5) / 3
    uv = np.stack(np.meshgrid(u, v), axis=-1)
    assert np.allclose(sample_bilinear(height, uv), height, rtol=0, atol=1e-12)


def test_between_texels_is_linear_and_the_border_wraps_or_clamps():
    height = np.array([[0.0, 1.0]])
    assert sample_bilinear(height, [0.5, 0.5]) == pytest.approx(0.5)
    assert sample_bilinear(height, [0.0, 0.5], wrap=True) == pytest.approx(0.5)  # halfway to the tiled copy
    assert sample_bilinear(height, [0.0, 0.5], wrap=False) == pytest.approx(0.0)
    assert sample_bilinear(height, [1.0, 0.5], wrap=False) == pytest.approx(1.0)


def test_shift_is_tan_of_the_view_angle_times_uv_per_metre():
    shift = uv_shift_per_metre(_view(30.0, 90.0), (2.0, 3.0), max_angle=80.0)
    assert shift == pytest.approx([0.0, 3.0 * np.tan(np.radians(30.0))], abs=1e-12)
    assert np.array_equal(uv_shift_per_metre([0.0, 0.0, 1.0], (1.0, 1.0)), [0.0, 0.0])


def test_grazing_and_back_facing_views_stay_finite_and_limited():
    for angle in (89.9, 90.0, 120.0, 180.0):
        shift = uv_shift_per_metre(_view(angle), (1.0, 1.0), max_angle=45.0)
        assert np.all(np.isfinite(shift))
        assert np.hypot(*shift) <= 1.0 + 1e-12
    assert np.hypot(*uv_shift_per_metre(_view(89.9), (1.0, 1.0), 80.0)) == pytest.approx(np.tan(np.radians(80.0)))


def test_parallax_is_kaneko_closed_form_below_the_limit():
    height = np.full((4, 4), 0.25)
    uv = np.array([[0.3, 0.6]])
    out = parallax_uv(height, uv, _view(30.0), 0.02, (0.5, 0.5))
    expected = uv + [0.5 * np.tan(np.radians(30.0)) * 0.25 * 0.02, 0.0]
    assert out == pytest.approx(expected, abs=1e-15)


def test_height_scale_zero_changes_nothing_bit_for_bit():
    rng = np.random.default_rng(1)
    height = rng.random((8, 8))
    uv = rng.random((50, 2))
    view = _view(70.0, 33.0)
    assert np.array_equal(parallax_uv(height, uv, view, 0.0, (3.0, 3.0)), uv)
    assert np.array_equal(pom_uv(height, uv, view, 0.0, (3.0, 3.0)), uv)


@pytest.mark.parametrize("scale", [0.05, -0.05])
def test_pom_on_a_constant_height_hits_it_exactly(scale):
    height = np.full((5, 5), 0.4)
    uv = np.array([[0.5, 0.5]])
    shift = uv_shift_per_metre(_view(60.0), (1.0, 1.0), 80.0)
    out = pom_uv(height, uv, _view(60.0), scale, (1.0, 1.0), steps=7, refine=0)
    assert out == pytest.approx(uv + shift * 0.4 * scale, abs=1e-12)


def test_pom_on_a_ramp_finds_the_analytic_intersection():
    # h(u) = u on the clamped interior: the ray height and the surface are both linear, so interpolation is exact.
    cols = 64
    height = np.tile((np.arange(cols) + 0.5) / cols, (4, 1))
    uv = np.array([[0.5, 0.5]])
    view = _view(50.0, 180.0)  # looking along -u: the march heads towards larger u and higher ground
    scale, pu = 0.1, 1.0
    out = pom_uv(height, uv, view, scale, (pu, pu), steps=16, refine=3, wrap=False)
    k = -pu * np.tan(np.radians(50.0))  # d(uv.x)/d(ray height)
    # the ray: x = 0.5 + k * z; the surface: z = scale * x, so z = scale * 0.5 / (1 - scale * k)
    z = scale * 0.5 / (1.0 - scale * k)
    assert out[0, 0] == pytest.approx(0.5 + k * z, abs=1e-9)


def test_pom_converges_to_a_dense_march():
    n = 32
    x = (np.arange(n) + 0.5) / n
    height = 0.5 + 0.5 * np.sin(2 * np.pi * x)[None, :] * np.cos(2 * np.pi * x)[:, None]
    rng = np.random.default_rng(2)
    uv = rng.random((200, 2))
    view = _view(70.0, 20.0)
    dense = pom_uv(height, uv, view, 0.05, (2.0, 2.0), steps=4096, refine=10)
    coarse = pom_uv(height, uv, view, 0.05, (2.0, 2.0), steps=32, refine=5)
    assert np.percentile(np.abs(coarse - dense).max(axis=-1) * n, 95) < 0.05


@pytest.mark.parametrize("steps", [1, 256])
def test_extreme_step_counts_stay_finite_and_inside_the_guard_angles_shift(steps):
    rng = np.random.default_rng(3)
    height = rng.random((16, 16))
    uv = rng.random((100, 2))
    view = _view(89.9, 10.0)
    out = pom_uv(height, uv, view, 0.03, (1.0, 1.0), steps=steps, refine=2)
    assert np.all(np.isfinite(out))
    assert np.all(np.hypot(*(out - uv).T) <= 0.03 * np.tan(np.radians(POM_MAX_ANGLE)) + 1e-12)


def test_bad_inputs_raise_a_parallax_error():
    with pytest.raises(ParallaxError, match="steps"):
        pom_uv(np.zeros((2, 2)), [[0.5, 0.5]], [0, 0, 1], 0.1, (1, 1), steps=0)
    with pytest.raises(ParallaxError, match="NaN"):
        sample_bilinear(np.array([[np.nan]]), [0.5, 0.5])
    with pytest.raises(ParallaxError, match="shape"):
        sample_bilinear(np.zeros(3), [0.5, 0.5])

"""height_to_normal / normal_to_height: each clause of the contract, and the hard cases (no bpy)."""

import numpy as np
import pytest

from bumplab.bake import normals
from bumplab.bake.images import read_height, write_image
from bumplab.bake.normals import FILTERS, NormalMapError, height_to_normal, normal_to_height

STENCIL_FILTERS = [f for f in FILTERS if f != "spectral"]

# Independent reference: explicit (smoothing ⊗ derivative) kernels, float64, np.pad.
KERNELS = {
    "central": (np.array([1.0]), np.array([-1.0, 0.0, 1.0]) / 2),
    "prewitt": (np.array([1.0, 1.0, 1.0]) / 3, np.array([-1.0, 0.0, 1.0]) / 2),
    "sobel": (np.array([1.0, 2.0, 1.0]) / 4, np.array([-1.0, 0.0, 1.0]) / 2),
    "scharr": (np.array([3.0, 10.0, 3.0]) / 16, np.array([-1.0, 0.0, 1.0]) / 2),
    "sobel5": (np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 16, np.array([-1.0, -2.0, 0.0, 2.0, 1.0]) / 8),
}


def reference_normals(height, sx, sy, scale, filter, wrap, directx=False):
    smooth, deriv = KERNELS[filter]
    h = np.asarray(height, np.float64)
    rows, cols = h.shape
    pad = 2
    p = np.pad(h, pad, mode="wrap" if wrap else "edge")
    d_col = np.zeros_like(h)
    d_row = np.zeros_like(h)
    rs, rd = len(smooth) // 2, len(deriv) // 2
    for i, ws in enumerate(smooth):
        for j, wd in enumerate(deriv):
            d_col += ws * wd * p[pad + i - rs: pad + i - rs + rows, pad + j - rd: pad + j - rd + cols]
            d_row += ws * wd * p[pad + j - rd: pad + j - rd + rows, pad + i - rs: pad + i - rs + cols]
    dh_du = d_col * scale / sx
    dh_dv = -d_row * scale / sy  # rows grow downwards, v upwards
    n = np.stack([-dh_du, -dh_dv, np.ones_like(h)], axis=-1)
    if directx:
        n[..., 1] *= -1
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def angle_deg(a, b):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=-1)))


def analytic_normals(dh_du, dh_dv):
    n = np.stack([-dh_du, -dh_dv, np.ones_like(dh_du)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def grid(rows, cols):
    i, j = np.mgrid[0:rows, 0:cols].astype(np.float64)
    return i, j


# --- the contract, against the reference ------------------------------------------------


@pytest.mark.parametrize("filter", STENCIL_FILTERS)
@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize(
    "shape, texel, scale, convention",
    [
        ((17, 23), (1.0, 1.0), 1.0, "OPENGL"),
        ((23, 17), (0.5, 2.0), 3.0, "DIRECTX"),
        ((9, 40), (0.01, 0.03), -0.05, "OPENGL"),
        ((3, 2), (1.0, 1.0), 2.0, "OPENGL"),
    ],
)
def test_matches_explicit_kernel_reference(filter, wrap, shape, texel, scale, convention):
    rng = np.random.default_rng(abs(hash((filter, wrap, shape))) % 2**32)
    height = rng.random(shape).astype(np.float32)
    got = height_to_normal(height, texel, scale, filter, wrap, convention)
    want = reference_normals(height, *texel, scale, filter, wrap, convention == "DIRECTX")
    assert got.shape == shape + (3,) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, atol=2e-6)


@pytest.mark.parametrize("filter", STENCIL_FILTERS)
@pytest.mark.parametrize("workers", [1, 2])
def test_chunk_boundaries_and_threads_do_not_change_the_result(monkeypatch, filter, workers):
    rng = np.random.default_rng(7)
    height = rng.random((37, 41)).astype(np.float32)
    want = reference_normals(height, 1.0, 1.0, 2.0, filter, True)
    monkeypatch.setattr(normals, "_CHUNK_ELEMENTS", 3 * 41)  # 3-row chunks
    monkeypatch.setattr(normals, "_workers", lambda chunks: workers)
    np.testing.assert_allclose(height_to_normal(height, (1, 1), 2.0, filter), want, atol=2e-6)


def test_row_zero_is_the_top_and_v_points_up():
    # Height grows with the row index, i.e. downwards: it falls towards +v, so ∂h/∂v < 0
    # and the OpenGL normal leans towards +v (green > 0).
    i, _ = grid(8, 8)
    n = height_to_normal(i, (1.0, 1.0), 0.5, "central", wrap=False)
    interior = n[2:-2, 2:-2]
    np.testing.assert_allclose(interior[..., 1], 0.5 / np.sqrt(1.25), rtol=1e-6)
    np.testing.assert_allclose(interior[..., 0], 0.0, atol=1e-7)


def test_u_points_right():
    _, j = grid(8, 8)
    n = height_to_normal(j, (1.0, 1.0), 0.5, "central", wrap=False)
    np.testing.assert_allclose(n[2:-2, 2:-2, 0], -0.5 / np.sqrt(1.25), rtol=1e-6)


@pytest.mark.parametrize("filter", STENCIL_FILTERS)
def test_ramp_slope_is_in_world_units(filter):
    # 0.3 height units per column × scale 0.02 m / (0.004 m per texel) = slope 1.5;
    # 0.1 per row downwards × 0.02 / 0.01 = 0.2 m/m falling towards +v.
    i, j = grid(16, 20)
    height = 0.3 * j + 0.1 * i
    n = height_to_normal(height, (0.004, 0.01), 0.02, filter, wrap=False)
    want = analytic_normals(np.full(i.shape, 1.5), np.full(i.shape, -0.2))
    assert angle_deg(n[3:-3, 3:-3], want[3:-3, 3:-3]).max() < 1e-4


def test_scale_and_texel_size_only_matter_as_their_ratio():
    rng = np.random.default_rng(3)
    height = rng.random((12, 14))
    a = height_to_normal(height, (0.5, 0.25), 1.0, "sobel")
    b = height_to_normal(height, (1.0, 0.5), 2.0, "sobel")
    np.testing.assert_allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("filter", FILTERS)
def test_directx_negates_green_only(filter):
    rng = np.random.default_rng(5)
    height = rng.random((16, 16))
    gl = height_to_normal(height, (1, 1), 1.0, filter, convention="OPENGL")
    dx = height_to_normal(height, (1, 1), 1.0, filter, convention="DIRECTX")
    np.testing.assert_array_equal(dx[..., 0], gl[..., 0])
    np.testing.assert_array_equal(dx[..., 1], -gl[..., 1])
    np.testing.assert_array_equal(dx[..., 2], gl[..., 2])


def test_wrap_tiles_and_clamp_extends_the_border():
    height = np.array([[0.0, 1.0, 2.0, 3.0, 10.0]])
    wrapped = height_to_normal(height, (1, 1), 1.0, "central", wrap=True)
    clamped = height_to_normal(height, (1, 1), 1.0, "central", wrap=False)
    # Column 0: wrap sees (h[1] − h[4]) / 2 = −4.5; clamp sees (h[1] − h[0]) / 2 = 0.5.
    slope_wrapped = -wrapped[0, 0, 0] / wrapped[0, 0, 2]
    slope_clamped = -clamped[0, 0, 0] / clamped[0, 0, 2]
    assert slope_wrapped == pytest.approx(-4.5, rel=1e-6)
    assert slope_clamped == pytest.approx(0.5, rel=1e-6)
    # Interior columns do not care.
    np.testing.assert_array_equal(wrapped[:, 1:4], clamped[:, 1:4])


# --- accuracy on analytic fields ---------------------------------------------------------

# Mean angular error bounds in degrees on a 128² sinusoid of period 32 texels and
# 0.5 m/m peak slope: the stencils' truncation error, measured, with ~2× headroom.
SINUSOID_MEAN_DEG = {"central": 0.16, "prewitt": 0.5, "sobel": 0.4, "scharr": 0.35,
                     "sobel5": 0.9, "spectral": 1e-5}
# (mean, max) on a 96² Gaussian bump, sigma 10 texels, 0.8 m/m steepest slope.
GAUSSIAN_DEG = {"central": (0.02, 0.15), "prewitt": (0.03, 0.25), "sobel": (0.025, 0.2),
                "scharr": (0.02, 0.2), "sobel5": (0.05, 0.5), "spectral": (1e-4, 4e-3)}


@pytest.mark.parametrize("filter", FILTERS)
def test_sinusoid_accuracy(filter):
    size, period, amplitude = 128, 32, 0.5 * 32 / (2 * np.pi)
    i, j = grid(size, size)
    k = 2 * np.pi / period
    height = amplitude * np.sin(k * j) * np.cos(k * i)
    dh_du = amplitude * k * np.cos(k * j) * np.cos(k * i)
    dh_dv = amplitude * k * np.sin(k * j) * np.sin(k * i)  # −∂/∂row
    n = height_to_normal(height, (1, 1), 1.0, filter)
    error = angle_deg(n, analytic_normals(dh_du, dh_dv))
    assert error.mean() < SINUSOID_MEAN_DEG[filter]


@pytest.mark.parametrize("filter", FILTERS)
def test_gaussian_bump_accuracy(filter):
    size, sigma = 96, 10.0
    i, j = grid(size, size)
    c = size / 2
    height = 8.0 * np.exp(-((i - c) ** 2 + (j - c) ** 2) / (2 * sigma**2))
    dh_du = -(j - c) / sigma**2 * height
    dh_dv = (i - c) / sigma**2 * height
    n = height_to_normal(height, (1, 1), 1.0, filter)
    error = angle_deg(n, analytic_normals(dh_du, dh_dv))
    mean_bound, max_bound = GAUSSIAN_DEG[filter]
    assert error.mean() < mean_bound and error.max() < max_bound


def test_spectral_is_exact_on_band_limited_maps():
    rows, cols = 48, 64
    i, j = grid(rows, cols)
    height = 0.7 * np.sin(2 * np.pi * 3 * j / cols + 0.3) + 0.4 * np.cos(2 * np.pi * 5 * i / rows)
    sx, sy, scale = 0.01, 0.02, 0.01
    dh_du = 0.7 * 2 * np.pi * 3 / cols * np.cos(2 * np.pi * 3 * j / cols + 0.3) * scale / sx
    dh_dv = 0.4 * 2 * np.pi * 5 / rows * np.sin(2 * np.pi * 5 * i / rows) * scale / sy
    n = height_to_normal(height, (sx, sy), scale, "spectral")
    assert angle_deg(n, analytic_normals(dh_du, dh_dv)).max() < 1e-4


def test_spectral_needs_wrap():
    with pytest.raises(NormalMapError, match="wrap"):
        height_to_normal(np.zeros((4, 4)), filter="spectral", wrap=False)


def periodic_field(rows, cols, seed):
    rng = np.random.default_rng(seed)
    i, j = grid(rows, cols)
    height = np.zeros((rows, cols))
    for _ in range(6):
        fi, fj = rng.integers(1, 5, size=2)
        height += rng.normal() * np.sin(2 * np.pi * (fi * i / rows + fj * j / cols) + rng.uniform(0, 6))
    return height


@pytest.mark.parametrize("filter", ["spectral", "central", "sobel"])
@pytest.mark.parametrize("convention", ["OPENGL", "DIRECTX"])
def test_normal_to_height_round_trip(filter, convention):
    height = periodic_field(64, 96, seed=11)
    texel, scale = (0.01, 0.015), 0.03
    n = height_to_normal(height, texel, scale, filter, convention=convention)
    back = normal_to_height(n, texel, scale, convention=convention)
    assert back.shape == height.shape and back.dtype == np.float32
    error = (back - back.mean()) - (height - height.mean())
    rms = np.sqrt(np.mean(error**2))
    assert rms < 0.01 * np.ptp(height)


def test_normal_to_height_rejects_non_finite():
    n = np.zeros((4, 4, 3))
    n[..., 2] = 1
    n[1, 1, 0] = np.nan
    with pytest.raises(NormalMapError, match="NaN"):
        normal_to_height(n)


# --- hard cases ------------------------------------------------------------------------


@pytest.mark.parametrize("filter", FILTERS)
@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("convention", ["OPENGL", "DIRECTX"])
def test_constant_height_is_exactly_up(filter, wrap, convention):
    if filter == "spectral" and not wrap:
        pytest.skip("spectral is wrap-only")
    height = np.full((13, 70), 0.337, dtype=np.float32)
    n = height_to_normal(height, (0.013, 0.007), 3.3, filter, wrap, convention)
    assert np.all(n == np.array([0.0, 0.0, 1.0], dtype=np.float32))


@pytest.mark.parametrize("filter", FILTERS)
@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (2, 2), (5, 130), (130, 5)])
def test_tiny_and_thin_maps(filter, shape):
    rng = np.random.default_rng(1)
    height = rng.random(shape)
    n = height_to_normal(height, (1, 1), 1.0, filter)
    assert n.shape == shape + (3,)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-6)
    if filter != "spectral":
        np.testing.assert_allclose(n, reference_normals(height, 1, 1, 1.0, filter, True), atol=2e-6)


def test_one_by_one_is_flat():
    for filter in FILTERS:
        assert np.all(height_to_normal(np.array([[5.0]]), filter=filter) == [0, 0, 1])


def test_one_row_ramp_clamped():
    height = np.arange(9, dtype=np.float32)[None, :]
    n = height_to_normal(height, (1, 1), 2.0, "sobel", wrap=False)
    np.testing.assert_allclose(n[0, 1:-1], [[-2 / np.sqrt(5), 0, 1 / np.sqrt(5)]] * 7, atol=1e-6)


def test_non_square_map_and_texels_match_reference():
    rng = np.random.default_rng(2)
    height = rng.random((31, 77))
    n = height_to_normal(height, (0.001, 0.004), 0.01, "scharr", wrap=False)
    np.testing.assert_allclose(n, reference_normals(height, 0.001, 0.004, 0.01, "scharr", False), atol=2e-6)


@pytest.mark.parametrize("filter", ["central", "sobel"])
def test_16bit_quantized_ramp_has_no_banding_beyond_quantization(tmp_path, filter):
    # A 0..1 ramp over 1000 columns stored in a 16-bit PNG: each texel steps ~65.5 codes.
    # Reading back, the per-texel slope may err by at most one code per 2 texels
    # (central: two values each off by ≤ half a code); anything more is banding.
    cols = 1000
    ramp = np.tile(np.linspace(0.0, 1.0, cols, dtype=np.float64), (4, 1))
    path = tmp_path / "ramp16.png"
    write_image(path, ramp[:, :, None], depth="16")
    height = read_height(path)
    n = height_to_normal(height, (1, 1), 1.0, filter, wrap=False)
    slope = -n[:, 2:-2, 0] / n[:, 2:-2, 2]
    true_slope = 1.0 / (cols - 1)
    code = 1.0 / 65535
    assert np.abs(slope - true_slope).max() <= 0.5 * code + 1e-7
    # 8-bit would band: the same check fails by a wide margin there.
    path8 = tmp_path / "ramp8.png"
    write_image(path8, ramp[:, :, None], depth="8")
    n8 = height_to_normal(read_height(path8), (1, 1), 1.0, filter, wrap=False)
    slope8 = -n8[:, 2:-2, 0] / n8[:, 2:-2, 2]
    assert np.abs(slope8 - true_slope).max() > 10 * code


@pytest.mark.parametrize("filter", FILTERS)
@pytest.mark.parametrize("magnitude", [1e6, 1e30, 1e36])
def test_huge_slopes_stay_unit_with_positive_z(filter, magnitude):
    # Heights this large overflow float32 slopes (the largest scale, 1e6, times 1e36 heights: far beyond).
    i, j = grid(16, 16)
    height = np.sin(2 * np.pi * j / 16) + 0.5 * np.cos(2 * np.pi * i / 16)
    scale = 1e6
    n = height_to_normal((height * magnitude).astype(np.float32), (1, 1), scale, filter)
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(np.linalg.norm(n.astype(np.float64), axis=-1), 1.0, atol=1e-6)
    assert np.all(n[..., 2] > 0)
    moderate = height_to_normal(height, (1, 1), 1.0, filter)
    # Where the slope is clearly non-zero the direction in the tangent plane is kept.
    strong = np.abs(moderate[..., 0]) > 0.05
    assert np.all(np.sign(n[..., 0][strong]) == np.sign(moderate[..., 0][strong]))


def test_tiny_texel_is_just_a_steep_slope():
    rng = np.random.default_rng(4)
    height = rng.random((20, 20))
    tiny = height_to_normal(height, (1e-9, 1e-9), 1e-9, "sobel")
    unit = height_to_normal(height, (1.0, 1.0), 1.0, "sobel")
    np.testing.assert_allclose(tiny, unit, atol=1e-6)
    steep = height_to_normal(height, (1e-9, 1e-9), 1.0, "sobel")
    assert np.all(steep[..., 2] > 0) and np.all(np.isfinite(steep))


@pytest.mark.parametrize("filter", FILTERS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_height_raises(filter, bad):
    height = np.zeros((20, 30), dtype=np.float32)
    height[13, 4] = bad
    with pytest.raises(NormalMapError, match=r"NaN or infinity \(first at row 13, column 4\)"):
        height_to_normal(height, filter=filter)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"texel_size": (0, 1)}, "texel_size"),
        ({"texel_size": (1, np.inf)}, "texel_size"),
        ({"texel_size": 1.0}, "texel_size"),
        ({"scale": np.nan}, "scale"),
        ({"filter": "laplace"}, "filter must be one of"),
        ({"convention": "METAL"}, "convention"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(NormalMapError, match=match):
        height_to_normal(np.zeros((4, 4)), **kwargs)


@pytest.mark.parametrize("filter", FILTERS)
@pytest.mark.parametrize("scale", [-1e6, 1e6])
@pytest.mark.parametrize("texel", [1e-9, 1e6])
def test_every_scale_and_texel_inside_the_ranges_gives_unit_normals(filter, scale, texel):
    # The corners of bake.options' SCALE and TEXEL_SIZE ranges (test_options pins them), on heights up to
    # float32's largest: nothing overflows to inf or NaN.
    height = np.random.default_rng(5).uniform(-3e38, 3e38, (12, 12)).astype(np.float32)
    n = height_to_normal(height, (texel, texel), scale, filter)
    assert np.all(np.isfinite(n)) and np.all(n[..., 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(n.astype(np.float64), axis=-1), 1.0, atol=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    # Both baked all-black maps (every normal NaN, written as 0) and reported success.
    ({"scale": 1e308}, r"scale must be a number from -1e\+06 to 1e\+06 \(metres\), got 1e\+308"),
    ({"texel_size": (1e-320, 1e-320)},
     r"texel_size must be a positive number from 1e-09 to 1e\+06 \(metres\), got 1e-320"),
    ({"scale": -1e7}, "scale must be a number from"),
    ({"texel_size": (1.0, 0.0)}, "texel_size must be a positive number"),
    ({"texel_size": (-0.01, 0.01)}, "texel_size must be a positive number"),
    ({"scale": True}, "scale must be a number .*, got True"),
    ({"scale": "0.02"}, "scale must be a number .*, got '0.02'"),
])
def test_values_outside_the_declared_ranges_are_refused_not_baked_black(kwargs, match):
    with pytest.raises(NormalMapError, match=match):
        height_to_normal(np.random.default_rng(0).random((8, 8)), **kwargs)


def test_negative_scale_inverts_and_zero_scale_is_flat():
    height = np.random.default_rng(3).random((9, 11))
    up = height_to_normal(height, (0.01, 0.01), 0.05, "sobel")
    down = height_to_normal(height, (0.01, 0.01), -0.05, "sobel")
    np.testing.assert_array_equal(down[..., :2], -up[..., :2])
    np.testing.assert_array_equal(down[..., 2], up[..., 2])
    assert np.all(height_to_normal(height, (0.01, 0.01), 0.0, "sobel") == [0, 0, 1])


def test_bad_shapes_raise():
    for bad in (np.zeros(4), np.zeros((0, 3)), np.zeros((2, 2, 2))):
        with pytest.raises(NormalMapError, match="shape"):
            height_to_normal(bad)


def test_peak_memory_stays_near_the_output_size():
    import tracemalloc

    height = np.random.default_rng(0).random((4096, 4096), dtype=np.float32)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        normals = height_to_normal(height, filter="sobel")
        peak = tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()
    # The output itself plus a few chunk buffers per thread (~12 MB each); the issue allows ~3x.
    assert peak <= 1.25 * normals.nbytes


def test_thread_count_does_not_change_the_result():
    height = np.random.default_rng(8).random((2100, 257))  # three chunks
    one = height_to_normal(height, (1, 1), 3.0, "sobel5", threads=1)
    np.testing.assert_array_equal(height_to_normal(height, (1, 1), 3.0, "sobel5", threads=4), one)


def test_out_buffer_is_filled_and_returned():
    height = np.random.default_rng(0).random((8, 9))
    out = np.empty((8, 9, 3), np.float32)
    assert height_to_normal(height, out=out) is out
    np.testing.assert_array_equal(out, height_to_normal(height))
    with pytest.raises(NormalMapError, match="out must be"):
        height_to_normal(height, out=np.empty((8, 9, 3)))


# --- the benchmark's analytic fields ---------------------------------------------------


@pytest.mark.parametrize("name", ["sinusoid", "gaussian", "cone"])
def test_benchmark_fields_have_the_derivatives_they_claim(name):
    from bumplab.benchmarks.bake import field

    size = 512
    height, dh_du, dh_dv = field(name, size)
    # Central differences of the exact samples, away from the cone's kinks.
    num_du = (height[:, 2:] - height[:, :-2]) * size / 2
    num_dv = (height[:-2, :] - height[2:, :]) * size / 2  # v up: row above minus row below
    inner = np.s_[1:-1, 1:-1]
    error_u = np.abs(num_du[1:-1, :] - dh_du[inner])
    error_v = np.abs(num_dv[:, 1:-1] - dh_dv[inner])
    if name == "cone":
        r = np.hypot(*np.meshgrid(np.arange(size) - size / 2, np.arange(size) - size / 2))[inner]
        smooth = (np.abs(r - 0.3 * size) > 3) & (r > 8)  # the apex curves too fast for differences
        error_u, error_v = error_u[smooth], error_v[smooth]
    assert error_u.max() < 2e-3 and error_v.max() < 2e-3


def test_benchmark_runs_on_small_maps(capsys):
    import argparse

    from bumplab.benchmarks import bake

    parser = argparse.ArgumentParser()
    bake.add_arguments(parser)
    assert bake.run(parser.parse_args(["--sizes", "16", "--repeat", "1", "--no-speed"])) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("|")]
    assert len(rows) == 2 + len(FILTERS) * 4  # header, rule, one row per field and filter
    assert all(np.isfinite(float(row.split("|")[4])) for row in rows[2:])

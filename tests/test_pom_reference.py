"""The POM reference at grazing angles (no bpy): the exact hit, the variants, the tile cut, the shading normals and
the step count for an accuracy, each against a case with a known answer."""

import numpy as np
import pytest

from bumplab import choices
from bumplab.bake.normals import height_to_normal
from bumplab.bake.parallax import (NORMAL_SOURCES, VARIANTS, ParallaxError, first_hit, height_normal_ts,
                                   hit_error_texels, map_normal_ts, march_length_texels, pom_hit, pom_texture_reads,
                                   pom_uv, sample_bilinear, steps_for_accuracy, tile_interval, pom_ray)


def _view(angle_deg, azimuth):
    a, azimuth = np.radians(angle_deg), np.asarray(azimuth, dtype=float)
    return np.stack([np.sin(a) * np.cos(azimuth), np.sin(a) * np.sin(azimuth),
                     np.full_like(azimuth, np.cos(a))], axis=-1)


def _rays(count, angle, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((count, 2)), _view(angle, rng.random(count) * 2 * np.pi)


def _texture(function, size):
    centres = (np.arange(size) + 0.5) / size
    return function(centres[None, :], 1.0 - centres[:, None])  # row 0 is the top: v = 1 there


def _sinusoid(periods):
    w = 2 * np.pi * periods
    return lambda u, v: 0.5 + 0.5 * np.sin(w * u) * np.cos(w * v)


# -- a plane: every hit in closed form ---------------------------------------------------------------------------

PLANE = (0.3, 0.4, 0.2)  # h = a + b u + c v: bilinear interpolation reproduces it exactly inside the map


def _plane_hit(uv, view, scale):
    """The ray uv + tan(angle) (cos az, sin az) z meets z = scale h(uv) where both are linear in z."""
    a, b, c = PLANE
    slope = view[..., :2] / view[..., 2:3]
    # z = scale (a + b (u + su z) + c (v + sv z))  =>  z (1 - scale (b su + c sv)) = scale (a + b u + c v)
    z = scale * (a + b * uv[..., 0] + c * uv[..., 1]) / (1 - scale * (b * slope[..., 0] + c * slope[..., 1]))
    return uv + slope * z[..., None]


@pytest.mark.parametrize("angle", [85.0, 89.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_exact_hit_pom_and_relief_find_a_planes_intersection_at_grazing_angles(angle, sign):
    size = 64
    scale = sign * 0.2 / np.tan(np.radians(angle))  # the ray is 0.2 UV long: it stays inside the map
    height = _texture(lambda u, v: PLANE[0] + PLANE[1] * u + PLANE[2] * v + 0 * v, size)
    rng = np.random.default_rng(0)
    uv = 0.4 + 0.2 * rng.random((50, 2))
    view = _view(angle, rng.random(50) * 2 * np.pi)
    expected = _plane_hit(uv, view, scale)
    assert np.abs(expected - uv).max() * size > 2.0  # a shift of texels: a real test
    exact, covered = first_hit(height, uv, view, scale, (1.0, 1.0), wrap=False)
    assert covered.all()
    assert hit_error_texels(exact, expected, height.shape).max() < 1e-9
    for variant in ("POM", "RELIEF"):  # linear interpolation of two linear functions is exact
        hit = pom_uv(height, uv, view, scale, (1.0, 1.0), steps=8, refine=3, variant=variant, wrap=False)
        assert hit_error_texels(hit, expected, height.shape).max() < 1e-9, variant


def test_steep_parallax_takes_the_first_sample_under_the_plane():
    size, steps, scale = 64, 10, 0.004
    height = _texture(lambda u, v: PLANE[0] + PLANE[1] * u + PLANE[2] * v + 0 * v, size)
    uv, view = _rays(200, 87.0)
    uv = 0.4 + 0.2 * uv
    error = hit_error_texels(pom_uv(height, uv, view, scale, (1, 1), steps, 0, "STEEP", wrap=False),
                             _plane_hit(uv, view, scale), height.shape)
    spacing = np.hypot(*(pom_ray(uv, view, scale, (1, 1)).direction * size).T) / steps  # texels per step
    assert np.all(error <= spacing + 1e-9)
    assert np.mean(error / spacing) == pytest.approx(0.5, abs=0.1)  # uniform within the last step


# -- a sinusoid: the intersection of the continuous field ---------------------------------------------------------

def _analytic_hit(function, uv, view, scale):
    """First root of the ray height minus the continuous field: a fine scan of t, then bisection."""
    slope = view[:, :2] / view[:, 2:3]
    origin, direction = uv + slope * scale, -slope * scale

    def gap(t):
        return scale * (1 - t) - scale * function(origin[:, :1] + direction[:, :1] * t,
                                                  origin[:, 1:] + direction[:, 1:] * t)

    t = np.linspace(0.0, 1.0, 20001)[None, :]
    first = np.argmax(gap(t) <= 0.0, axis=1)
    lo, hi = t[0, np.maximum(first - 1, 0)][:, None], t[0, first][:, None]
    for _ in range(50):
        middle = 0.5 * (lo + hi)
        above = gap(middle) > 0.0
        lo, hi = np.where(above, middle, lo), np.where(above, hi, middle)
    return origin + direction * hi


@pytest.mark.parametrize("angle", [85.0, 89.0])
def test_the_march_meets_a_continuous_sinusoid_where_it_really_is_at_grazing_angles(angle):
    size, scale, field = 256, 0.02, _sinusoid(2)
    height = _texture(field, size)
    uv, view = _rays(100, angle)
    expected = _analytic_hit(field, uv, view, scale)
    exact, _ = first_hit(height, uv, view, scale, (1.0, 1.0))
    error = hit_error_texels(exact, expected, height.shape)  # the texture's own interpolation error
    assert np.percentile(error, 99) < 0.1 and error.max() < 0.5
    steps = steps_for_accuracy(height, scale, (1.0, 1.0), angle, rays=1024).steps
    hit = pom_uv(height, uv, view, scale, (1.0, 1.0), steps, 5)
    assert np.percentile(hit_error_texels(hit, expected, height.shape), 99) < 0.5
    limited = pom_uv(height, uv, view, scale, (1.0, 1.0), steps, 5, max_angle=80.0)  # as the chain was
    assert np.percentile(hit_error_texels(limited, expected, height.shape), 99) > 5.0


def test_the_exact_hit_is_what_a_very_dense_march_converges_to():
    rng = np.random.default_rng(4)
    height = rng.random((16, 16))
    uv, view = _rays(300, 88.0, seed=5)
    exact, _ = first_hit(height, uv, view, 0.02, (1.0, 1.0))
    dense = pom_uv(height, uv, view, 0.02, (1.0, 1.0), steps=16384, refine=20)
    error = hit_error_texels(dense, exact, height.shape)
    assert np.percentile(error, 99) < 1e-6


# -- the variants -------------------------------------------------------------------------------------------------

def test_relief_beats_pom_beats_steep_and_each_converges_as_steps_double():
    height = _texture(_sinusoid(4), 64)
    uv, view = _rays(2000, 85.0)
    exact, _ = first_hit(height, uv, view, 0.05, (1.0, 1.0))

    def p99(variant, steps):
        hit = pom_uv(height, uv, view, 0.05, (1.0, 1.0), steps, 5, variant)
        return np.percentile(hit_error_texels(hit, exact, height.shape), 99)

    errors = {variant: [p99(variant, steps) for steps in (64, 128, 256)] for variant in VARIANTS}
    for steps_index in range(3):
        steep, pom, relief = (errors[v][steps_index] for v in ("STEEP", "POM", "RELIEF"))
        assert relief < pom < steep, errors
    for variant, series in errors.items():
        assert series[0] > series[1] > series[2] or series[0] < 1e-3, (variant, series)
    assert errors["STEEP"][2] < 0.5 and errors["RELIEF"][0] < 0.01


def test_texture_reads_count_each_variants_samples_and_normal():
    assert pom_texture_reads(32, 5) == 1 + 32 + 5 + 1  # RELIEF, the baked normal map: the operator's setup
    assert pom_texture_reads(32, 5, "RELIEF", "HEIGHT") == 1 + 32 + 5 + 4
    assert pom_texture_reads(32, 5, "POM", "MAP") == pom_texture_reads(32, 5, "STEEP", "MAP") == 1 + 32 + 1
    with pytest.raises(ParallaxError, match="variant"):
        pom_texture_reads(8, 0, "CONE")
    with pytest.raises(ParallaxError, match="normal"):
        pom_texture_reads(8, 0, "POM", "BUMP")
    with pytest.raises(ParallaxError, match="variant"):
        pom_uv(np.zeros((2, 2)), [[0.5, 0.5]], [0, 0, 1], 0.1, (1, 1), variant="CONE")


def test_the_enum_items_name_the_references_variants_and_normal_sources():
    assert tuple(item[0] for item in choices.POM_VARIANT_ITEMS) == VARIANTS
    assert {item[0] for item in choices.POM_NORMAL_ITEMS} == set(NORMAL_SOURCES)


# -- not tiling: the march stops at the tile ----------------------------------------------------------------------

def test_tile_interval_is_where_the_ray_is_inside_the_tile():
    uv = np.array([[0.5, 0.5], [0.9, 0.5], [0.5, 0.5]])
    view = np.array([_view(80.0, 0.0), _view(80.0, 0.0), [0.0, 0.0, 1.0]])
    ray = pom_ray(uv, view, 0.1, (1.0, 1.0))
    start, end = tile_interval(ray)
    reach = 0.1 * np.tan(np.radians(80.0))  # UV from the top of the relief to the surface
    assert start[0] == pytest.approx((0.5 + reach - 1.0) / reach) and end[0] == 1.0
    assert start[1] == pytest.approx((0.9 + reach - 1.0) / reach)
    assert (start[2], end[2]) == (0.0, 1.0)  # straight down: inside all along
    outside = pom_ray(np.array([[1.5, 0.5]]), np.array([[0.0, 0.0, 1.0]]), 0.1, (1.0, 1.0))
    start, end = tile_interval(outside)
    assert start[0] > end[0]


@pytest.mark.parametrize("march", ["first_hit", "RELIEF", "POM"])
def test_not_tiling_cuts_the_tile_where_the_ray_passes_under_its_edge_or_leaves_it(march):
    """A constant height 0.5 seen at 80 degrees along +u: the relief's edge at u = 1 hides a strip
    tan(80) * 0.5 * scale wide behind it (the ray enters under it); with the relief below the surface, the rays
    of the strip as wide at u = 0 leave the tile before they reach it."""
    height = np.full((32, 32), 0.5)
    u = (np.arange(400) + 0.5) / 400
    uv = np.stack([u, np.full_like(u, 0.5)], axis=-1)
    view = _view(80.0, np.zeros(400))
    strip = np.tan(np.radians(80.0)) * 0.5 * 0.1

    def run(scale, wrap):
        if march == "first_hit":
            return first_hit(height, uv, view, scale, (1.0, 1.0), wrap=wrap)
        return pom_hit(height, uv, view, scale, (1.0, 1.0), steps=16, refine=5, variant=march, wrap=wrap)

    for scale, cut in ((0.1, u > 1.0 - strip), (-0.1, u < strip)):
        hit, covered = run(scale, wrap=False)
        far = np.abs(u - (1.0 - strip if scale > 0 else strip)) > 2 * strip / 16  # away from the cut's edge
        assert np.array_equal(covered[far], ~cut[far]), scale
        assert np.all((hit[covered] >= 0.0) & (hit[covered] <= 1.0))
        assert run(scale, wrap=True)[1].all()  # tiling: the wrapped texture is hit everywhere


def test_march_and_exact_hit_agree_on_what_the_tile_covers():
    height = _texture(_sinusoid(3), 48)
    uv, view = _rays(3000, 86.0)
    _, exact = first_hit(height, uv, view, 0.05, (1.0, 1.0), wrap=False)
    _, marched = pom_hit(height, uv, view, 0.05, (1.0, 1.0), steps=256, refine=5, wrap=False)
    assert 0.2 < exact.mean() < 0.9  # a real mix of cut and covered pixels
    assert np.mean(exact != marched) < 0.005


# -- shading normals ------------------------------------------------------------------------------------------------

def test_the_height_normal_of_a_plane_is_the_planes_normal():
    height = _texture(lambda u, v: PLANE[0] + PLANE[1] * u + PLANE[2] * v + 0 * v, 32)
    uv = 0.2 + 0.6 * np.random.default_rng(0).random((20, 2))
    scale, per_metre = 0.3, (2.0, 0.5)  # 0.5 m by 2 m of tile
    expected = np.array([-scale * PLANE[1] * 2.0, -scale * PLANE[2] * 0.5, 1.0])
    expected /= np.linalg.norm(expected)
    assert np.abs(height_normal_ts(height, uv, scale, per_metre, wrap=False) - expected).max() < 1e-12


def test_the_height_normal_is_closer_to_the_analytic_normal_than_the_baked_sobel_map():
    """README's choice of the POM shading normal: the height differenced at the hit, not the baked map."""
    size, scale, w = 64, 0.05, 2 * np.pi * 4
    height = _texture(_sinusoid(4), size)
    uv = np.random.default_rng(0).random((3000, 2))
    u, v = uv[:, 0], uv[:, 1]
    truth = np.stack([-0.5 * w * np.cos(w * u) * np.cos(w * v) * scale,
                      0.5 * w * np.sin(w * u) * np.sin(w * v) * scale, np.ones_like(u)], axis=-1)
    truth /= np.linalg.norm(truth, axis=-1, keepdims=True)

    def p99_deg(normals):
        return np.percentile(np.degrees(np.arccos(np.clip((normals * truth).sum(-1), -1, 1))), 99)

    from_height = p99_deg(height_normal_ts(height, uv, scale, (1.0, 1.0)))
    baked = height_to_normal(height, (1 / size, 1 / size), scale, "sobel")
    from_map = p99_deg(map_normal_ts(baked, uv))
    assert from_height < 0.6 * from_map, (from_height, from_map)
    assert from_height < 1.5


def test_the_map_normal_is_the_map_read_bilinearly_and_normalized():
    normal_map = np.zeros((4, 4, 3))
    normal_map[..., 2] = 1.0
    normal_map[:, 2:, 0] = 1.0  # right half leans along +u
    n = map_normal_ts(normal_map, np.array([[0.5, 0.5], [0.2, 0.5]]))
    assert n[0] == pytest.approx(np.array([0.5, 0.0, 1.0]) / np.hypot(0.5, 1.0))
    assert n[1] == pytest.approx([0.0, 0.0, 1.0])
    with pytest.raises(ParallaxError, match="normal_map"):
        map_normal_ts(np.zeros((4, 4)), [[0.5, 0.5]])


# -- the step count for an accuracy --------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", VARIANTS)
def test_the_steps_found_reach_the_target_on_other_rays_and_a_third_as_many_do_not(variant):
    height = _texture(_sinusoid(4), 64)
    found = steps_for_accuracy(height, 0.05, (1.0, 1.0), 85.0, variant, rays=2048)
    assert found.reached and found.error_texels <= 0.5
    assert found.march_texels == pytest.approx(0.05 * np.tan(np.radians(85.0)) * 64)
    uv, view = _rays(4096, 85.0, seed=7)
    exact, _ = first_hit(height, uv, view, 0.05, (1.0, 1.0))

    def p99(steps):
        hit = pom_uv(height, uv, view, 0.05, (1.0, 1.0), steps, 5, variant)
        return np.percentile(hit_error_texels(hit, exact, height.shape), 99)

    assert p99(found.steps) <= 0.5
    assert p99(found.steps // 3) > 0.5  # conservative by its margin (three standard errors), not by more


def test_steeper_views_and_higher_relief_need_more_steps():
    height = _texture(_sinusoid(4), 64)

    def steps(angle, scale):
        return steps_for_accuracy(height, scale, (1.0, 1.0), angle, "RELIEF", rays=1024).steps

    assert steps(80.0, 0.05) < steps(85.0, 0.05) < steps(88.0, 0.05)
    assert steps(85.0, 0.02) < steps(85.0, 0.05)
    assert march_length_texels(89.0, 0.05, (1.0, 1.0), (64, 64)) == pytest.approx(0.05 * np.tan(np.radians(89)) * 64)


def test_a_step_budget_too_small_says_so_with_the_error_it_gives():
    height = _texture(_sinusoid(4), 64)
    found = steps_for_accuracy(height, 0.05, (1.0, 1.0), 89.0, "RELIEF", max_steps=48, rays=512)
    assert not found.reached and found.steps == 48 and found.error_texels > 0.5


def test_bad_step_searches_raise_a_parallax_error():
    height = np.zeros((4, 4))
    for kwargs, match in (({"max_angle": 90.0}, "max_angle"), ({"max_steps": 0}, "max_steps"),
                          ({"quantile": 100.0}, "quantile"), ({"variant": "X"}, "variant")):
        arguments = {"max_angle": 85.0, **kwargs}
        with pytest.raises(ParallaxError, match=match):
            steps_for_accuracy(height, 0.05, (1.0, 1.0), **arguments)


def test_sampling_outside_the_tile_without_tiling_clamps_and_first_hit_scale_zero_is_the_uv():
    height = np.array([[0.0, 1.0]])
    assert sample_bilinear(height, [1.5, 0.5], wrap=False) == 1.0
    uv = np.random.default_rng(0).random((10, 2))
    assert np.array_equal(first_hit(np.ones((4, 4)), uv, _view(70.0, np.zeros(10)), 0.0, (1, 1))[0], uv)

"""The self-shadow reference (no bpy): `pom_shadow` (the march the node chain mirrors) and `shadowed_exact` (its
oracle), each against a case with a known answer."""

import numpy as np
import pytest

from bumplab.bake.heightfields import bricks_and_rivets
from bumplab.bake.parallax import (ParallaxError, pom_shadow, pom_texture_reads, sample_bilinear, shadow_ray,
                                   shadow_texture_reads, shadowed_exact)

SIZE = 64
SCALE = 0.03


def _light(angle_deg, azimuth):
    """Towards the light in tangent space: `angle_deg` from the normal, `azimuth` radians from +u towards +v."""
    a = np.radians(angle_deg)
    return np.array([np.sin(a) * np.cos(azimuth), np.sin(a) * np.sin(azimuth), np.cos(a)])


def _row_of_uvs(count=400, v=0.5):
    return np.stack([(np.arange(count) + 0.5) / count, np.full(count, v)], axis=-1)


def _box(size=SIZE, lo=24, hi=40):
    """Height 1 on the texels [lo, hi) in u (every row), 0 elsewhere: a wall across the tile."""
    height = np.zeros((size, size))
    height[:, lo:hi] = 1.0
    return height


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_a_flat_field_and_a_light_overhead_cast_no_shadow():
    rng = np.random.default_rng(0)
    uv = rng.random((500, 2))
    flat = np.full((SIZE, SIZE), 0.7)
    for angle in (0.0, 60.0, 89.0):
        assert not shadowed_exact(flat, uv, _light(angle, 1.0), SCALE, (1.0, 1.0)).any()
        assert np.all(pom_shadow(flat, uv, _light(angle, 1.0), SCALE, (1.0, 1.0), steps=8) == 1.0)
    bricks = bricks_and_rivets(SIZE)
    # Straight up from a height field the light's ray is never under it.
    assert not shadowed_exact(bricks, uv, _light(0.0, 0.0), SCALE, (1.0, 1.0)).any()
    assert np.all(pom_shadow(bricks, uv, _light(0.0, 0.0), SCALE, (1.0, 1.0), steps=8) == 1.0)


@pytest.mark.parametrize("angle", [45.0, 70.0])
def test_a_wall_shadows_the_floor_as_far_as_its_height_reaches_towards_the_light(angle):
    """Light towards +u: the wall's top edge (texel centre lo + 0.5) shadows the floor on its -u side over
    scale * tan(angle) * uv_per_metre, and the ramp up to it, which faces away from the light."""
    height = _box()
    per_metre = (2.0, 2.0)
    uv = _row_of_uvs()
    top_edge = (24 + 0.5) / SIZE
    length = SCALE * np.tan(np.radians(angle)) * per_metre[0]
    assert length * SIZE > 3.0  # a shadow of several texels
    exact = shadowed_exact(height, uv, _light(angle, 0.0), SCALE, per_metre)
    u = uv[:, 0]
    inside = (u > top_edge - length + 1.0 / SIZE) & (u < top_edge - 1e-6)
    outside = (u < top_edge - length - 1.0 / SIZE) | (u > top_edge + 1e-6)
    assert exact[inside].all() and not exact[outside & (u < 0.9)].any()
    # The wall's far side faces the light: lit. Its top is lit. The floor beyond it (+u) too.
    marched = pom_shadow(height, uv, _light(angle, 0.0), SCALE, per_metre, steps=64) < 0.5
    assert marched[inside].all() and not marched[outside & (u < 0.9)].any()


def test_the_march_converges_to_the_exact_shadow_as_the_steps_double():
    height = bricks_and_rivets(128)
    rng = np.random.default_rng(1)
    uv = rng.random((6000, 2))
    light = _light(60.0, 0.4)
    exact = shadowed_exact(height, uv, light, SCALE, (1.0, 1.0))
    assert 0.05 < exact.mean() < 0.5  # a real share of the surface is in shadow
    ious = [_iou(pom_shadow(height, uv, light, SCALE, (1.0, 1.0), steps=n) < 0.5, exact) for n in (4, 16, 64)]
    assert ious[0] < ious[1] < ious[2]
    assert ious[2] > 0.99 and ious[0] < 0.9


def test_a_relief_below_the_surface_shadows_like_the_same_relief_raised():
    """Negative scale: the relief hangs below the surface; the same shape, shifted, casts the same shadows."""
    height = bricks_and_rivets(SIZE)
    rng = np.random.default_rng(2)
    uv = rng.random((3000, 2))
    light = _light(65.0, 2.0)
    raised = shadowed_exact(1.0 - height, uv, light, SCALE, (1.0, 1.0))
    sunk = shadowed_exact(height, uv, light, -SCALE, (1.0, 1.0))
    assert raised.mean() > 0.05 and np.array_equal(raised, sunk)
    marched = pom_shadow(height, uv, light, -SCALE, (1.0, 1.0), steps=64) < 0.5
    assert _iou(marched, sunk) > 0.97


def test_soft_shadows_fade_in_and_never_shadow_where_the_hard_shadow_is_lit():
    height = bricks_and_rivets(SIZE)
    rng = np.random.default_rng(3)
    uv = rng.random((3000, 2))
    light = _light(60.0, 0.7)
    hard = pom_shadow(height, uv, light, SCALE, (1.0, 1.0), steps=32)
    soft = pom_shadow(height, uv, light, SCALE, (1.0, 1.0), steps=32, softness=0.2)
    softer = pom_shadow(height, uv, light, SCALE, (1.0, 1.0), steps=32, softness=0.5)
    assert set(np.unique(hard)) <= {0.0, 1.0}
    assert np.all((soft >= 0.0) & (soft <= 1.0)) and np.all(soft[hard == 1.0] == 1.0)
    assert np.all(softer >= soft) and ((soft > 0.0) & (soft < 1.0)).mean() > 0.01  # a penumbra


def test_not_tiling_nothing_beyond_the_tiles_edge_occludes():
    """A bump on the border column only; the light's ray leaves the tile past the column and then, clamped, would
    read the bump beyond the edge: there is no relief there, so the point is lit, as the exact oracle says."""
    height = np.zeros((SIZE, SIZE))
    height[12:20, 0] = 1.0  # rows from the top: v around 0.72-0.8, at u < 1 / 64
    point = np.array([[0.1, 0.5]])
    light = _light(87.0, np.radians(135.0))
    ray = shadow_ray(height, point, light, SCALE, (1.0, 1.0), wrap=True)
    beyond = ray.hit + ray.shift * 0.02  # 2 cm up the ray: past the edge, beside the bump's row
    assert beyond[0, 0] < 0.0 and sample_bilinear(height, beyond, wrap=False)[0] * SCALE > 0.02
    assert not shadowed_exact(height, point, light, SCALE, (1.0, 1.0), wrap=False)[0]
    assert pom_shadow(height, point, light, SCALE, (1.0, 1.0), steps=32, wrap=False)[0] == 1.0
    clipped = shadow_ray(height, point, light, SCALE, (1.0, 1.0), wrap=False)
    edge = clipped.hit + clipped.shift * clipped.rise[..., None]
    assert abs(edge[0, 0]) < 1e-9  # the clipped ray ends on the tile's edge


def test_scale_zero_is_lit_and_bad_counts_raise():
    height = bricks_and_rivets(SIZE)
    uv = np.random.default_rng(4).random((100, 2))
    assert np.all(pom_shadow(height, uv, _light(80.0, 0.0), 0.0, (1.0, 1.0), steps=4) == 1.0)
    for steps, softness in ((0, 0.0), (2.5, 0.0), (4, -0.1), (4, float("nan"))):
        with pytest.raises(ParallaxError):
            pom_shadow(height, uv, _light(60.0, 0.0), SCALE, (1.0, 1.0), steps=steps, softness=softness)


def test_texture_reads_count_the_shadow_march():
    assert shadow_texture_reads(0) == 0
    assert shadow_texture_reads(16) == 17  # the height at the hit, then one per step
    assert pom_texture_reads(32, 5, shadow_steps=16) == pom_texture_reads(32, 5) + 17

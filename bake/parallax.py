"""Parallax offset and parallax occlusion mapping in numpy: the reference BumpLab's shader nodes are tested against.

Contract (every clause pinned by tests/test_parallax.py and tests/test_pom_reference.py):

- `height` is `(H, W)` float with row 0 the top of the image (as OpenImageIO reads it); values are usually 0..1.
  It is sampled the way Blender's Image Texture node samples with Linear interpolation: texel column i has its
  centre at u = (i + 0.5) / W, row r (from the top) at v = 1 - (r + 0.5) / H; `wrap=True` tiles (Repeat),
  `False` clamps to the border texels (Extend).
- `uv` is `(..., 2)`; `view_ts` is `(..., 3)`, the direction from the surface towards the eye in tangent space
  (x along +u, y along +v, z along the normal), unit length or not.
- `scale` is the height scale in metres: a height value h stands h * scale metres above the surface (below it when
  `scale` is negative). `uv_per_metre` is `(pu, pv)`, UV units per metre along +u and +v (1 / texel world size of
  the UV unit square).
- The UV shift per metre of height is `view_ts.xy / max(view_ts.z, |view_ts.xy| / tan(max_angle))`: the exact
  parallax up to `max_angle` from the normal, then limited (offset limiting), so grazing and back-facing views stay
  finite. PARALLAX uses 45 degrees, which is Welsh's limit: the shift never exceeds the height itself. POM uses
  `POM_MAX_ANGLE` (89.9 degrees), a guard for views at and behind 90 degrees, not an accuracy limit: the march
  length is |scale| * tan(view angle), so it grows with the view angle, and the accuracy at a view angle is set
  by the step count (`steps_for_accuracy`).
- `parallax_uv` is Kaneko's offset: uv + shift * h(uv) * scale.
- The POM ray is uv + shift * z for z from the top of the relief (max(scale, 0)) at t = 0 to its bottom
  (min(scale, 0)) at t = 1. The surface is hit where the ray height is at or below h * scale. Tiling
  (`wrap=True`) marches all of t in [0, 1]; not tiling, the march is the part of the ray inside the UV tile
  [0, 1]^2 (`tile_interval`), and a pixel is covered only if the ray meets the relief inside the tile and did not
  enter the tile through its side below the relief (both are where a true displaced tile shows what lies behind);
  the UV `pom_hit` returns for a pixel not covered means nothing.
- `pom_hit` marches `steps` equal steps over the marched interval; the variants (`VARIANTS`) then differ:
  STEEP takes the first sample on or under the surface (McGuire's steep parallax); POM interpolates linearly
  between the last sample above and the first under (Tatarchuk); RELIEF bisects that bracket `refine` times
  (Policarpo) and then interpolates the final bracket. Shader nodes cannot stop early, so exactly
  1 + steps (+ refine for RELIEF) samples are taken, each by the same step (`pom_step`), which the node chain
  mirrors. Scale 0 returns `uv` unchanged, bit for bit.
- `first_hit` is the exact first intersection of the same ray with the same bilinear height field (the ray
  crosses texel cells; inside one cell the field along the ray is a quadratic in t), the oracle the march is
  measured against (`hit_error_texels`).
- Shading normals at the hit, in tangent space: `height_normal_ts`, from the same bilinear field the march samples,
  differenced over one texel; `map_normal_ts`, a baked normal map read bilinearly there.
- `steps_for_accuracy` is the step count a variant needs so that a quantile of the hit error stays under a target
  number of texels at the largest view angle, measured on the height field itself against `first_hit`.
- Self-shadowing (McGuire & McGuire 2005; Tatarchuk 2006's soft shadows): `pom_shadow` marches from the hit
  toward a light through the same field and returns the light's visibility there (1 lit, 0 shadowed), the
  number the node chain multiplies the surface by; `shadowed_exact` is its oracle, the exact first intersection
  (`first_hit`) of the light's ray arriving at the hit. `light_ts` is the direction towards the light in tangent
  space, as `view_ts` is towards the eye.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import BumpLabError

PARALLAX_MAX_ANGLE = 45.0  # degrees; Welsh's offset limiting
POM_MAX_ANGLE = 89.9  # degrees; only keeps the march finite at and behind 90 degrees
VARIANTS = ("STEEP", "POM", "RELIEF")
NORMAL_SOURCES = ("MAP", "HEIGHT")
NORMAL_READS = {"MAP": 1, "HEIGHT": 4}  # the baked map once; the height at four half-texel offsets
CUT_T = -1.0  # not tiling, the march state's t_hi of a ray the tile's edge cuts


def pom_texture_reads(steps, refine, variant="RELIEF", normal="MAP", shadow_steps=0):
    """Texture reads of one POM shading sample: the height at the start and one per step (and per bisection for
    RELIEF), then the shading normal (`NORMAL_READS`; the defaults are the operator's setup: RELIEF, the baked
    map), then the self-shadow march (`shadow_texture_reads`). Cycles' shader stack limits this on some versions
    (`compat.max_shader_texture_reads`)."""
    check_variant(variant, normal)
    return (1 + int(steps) + (int(refine) if variant == "RELIEF" else 0) + NORMAL_READS[normal]
            + shadow_texture_reads(shadow_steps))


def shadow_texture_reads(shadow_steps):
    """Reads of the self-shadow march: the height at the hit, where the light's ray starts, and one per step;
    none without shadows (0 steps)."""
    return 1 + int(shadow_steps) if int(shadow_steps) > 0 else 0


class ParallaxError(BumpLabError, ValueError):
    """Invalid input to the parallax reference (shapes, non-finite values, step counts)."""


def check_variant(variant, normal="MAP"):
    if variant not in VARIANTS:
        raise ParallaxError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    if normal not in NORMAL_SOURCES:
        raise ParallaxError(f"normal must be one of {', '.join(NORMAL_SOURCES)}, got {normal!r}")


def _height(height):
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
        raise ParallaxError(f"height must be a non-empty (H, W) array, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ParallaxError("height contains NaN or infinite values")
    return h


def sample_bilinear(height, uv, wrap=True):
    """Height at `uv` (..., 2), bilinear as Blender's Linear interpolation; returns (...) float64."""
    h = _height(height)[::-1]  # row 0 at v = 0, as Blender stores images
    rows, cols = h.shape
    uv = np.asarray(uv, dtype=np.float64)
    x = uv[..., 0] * cols - 0.5
    y = uv[..., 1] * rows - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)

    def index(i, n):
        return np.mod(i, n) if wrap else np.clip(i, 0, n - 1)

    xa, xb = index(x0, cols), index(x0 + 1, cols)
    ya, yb = index(y0, rows), index(y0 + 1, rows)
    top = h[ya, xa] * (1 - fx) + h[ya, xb] * fx
    bottom = h[yb, xa] * (1 - fx) + h[yb, xb] * fx
    return top * (1 - fy) + bottom * fy


def uv_shift_per_metre(view_ts, uv_per_metre, max_angle=PARALLAX_MAX_ANGLE):
    """UV shift (..., 2) per metre of height for a view direction in tangent space, with offset limiting."""
    v = np.asarray(view_ts, dtype=np.float64)
    if v.shape[-1] != 3:
        raise ParallaxError(f"view_ts must have 3 components, got shape {v.shape}")
    if not 0.0 < max_angle < 90.0:
        raise ParallaxError(f"max_angle must lie strictly between 0 and 90 degrees, got {max_angle}")
    xy = v[..., :2]
    lateral = np.hypot(xy[..., 0], xy[..., 1])
    denominator = np.maximum(np.maximum(v[..., 2], lateral / np.tan(np.radians(max_angle))), 1e-6)
    return xy / denominator[..., None] * np.asarray(uv_per_metre, dtype=np.float64)


def parallax_uv(height, uv, view_ts, scale, uv_per_metre, wrap=True, max_angle=PARALLAX_MAX_ANGLE):
    """Kaneko's parallax offset with offset limiting: uv + shift * h(uv) * scale."""
    uv = np.asarray(uv, dtype=np.float64)
    shift = uv_shift_per_metre(view_ts, uv_per_metre, max_angle)
    return uv + shift * (sample_bilinear(height, uv, wrap) * scale)[..., None]


# -- the ray ----------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Ray:
    """The POM ray of each pixel: uv(t) = origin + direction * t, height z(t) = top - span * t, t in [0, 1]."""
    origin: np.ndarray  # (..., 2) UV at t = 0, the top of the relief
    direction: np.ndarray  # (..., 2) UV change from t = 0 to t = 1
    top: float
    span: float

    def uv(self, t):
        return self.origin + self.direction * np.asarray(t)[..., None]

    def z(self, t):
        return self.top - self.span * np.asarray(t)


def pom_ray(uv, view_ts, scale, uv_per_metre, max_angle=POM_MAX_ANGLE):
    uv = np.asarray(uv, dtype=np.float64)
    shift = uv_shift_per_metre(view_ts, uv_per_metre, max_angle)
    top, span = max(float(scale), 0.0), abs(float(scale))
    return Ray(uv + shift * top, -shift * span, top, span)


def tile_interval(ray):
    """(start, end): the t where the ray is inside the UV tile [0, 1]^2, within [0, 1]; start > end when never.

    The node group `bumplab_pom_clip` computes the same; a direction component under 1e-9 counts as 1e-9, so the
    division stays finite and a ray parallel to a tile edge is inside or outside it for all t.
    """
    direction = np.where(np.abs(ray.direction) < 1e-9, 1e-9, ray.direction)
    enter_lo = (0.0 - ray.origin) / direction
    enter_hi = (1.0 - ray.origin) / direction
    start = np.maximum(np.minimum(enter_lo, enter_hi).max(axis=-1), 0.0)
    end = np.minimum(np.maximum(enter_lo, enter_hi).min(axis=-1), 1.0)
    return start, end


def _surface_gap(height, ray, scale, wrap):
    """g(t) = ray height - surface height: the ray is on or under the surface where g <= 0."""
    return lambda t: ray.z(t) - scale * sample_bilinear(height, ray.uv(t), wrap)


def _marched_interval(ray, shape, wrap):
    if wrap:
        zeros = np.zeros(shape)
        return zeros, zeros + 1.0
    return tile_interval(ray)


def _cut(entry_hit, start, end):
    """Not tiling, a ray that meets the relief at its entry into the tile's side passed under the relief, and a
    ray that is never inside the tile (start > end) meets nothing."""
    return (entry_hit & (start > 0.0)) | (start > end)


# -- the march --------------------------------------------------------------------------------------------------

def pom_step(state, dt, sample, t_end=1.0, bisect=False):
    """One march step, shared by the linear and the bisection phase (the node group `bumplab_pom_step`).

    `state` is (t_lo, g_lo, t_hi, g_hi, found); g(t) = ray height - surface height, hit where g <= 0. Until a hit
    the probe advances by `dt` (capped at the marched interval's end `t_end`). After it, a bisection step
    (`bisect`) probes the middle of [t_lo, t_hi]; a linear step probes t_hi again, which leaves the state as it
    is: the march has stopped, as a loop would, and the nodes need no second select. `sample(t)` returns g(t).
    """
    t_lo, g_lo, t_hi, g_hi, found = state
    t = np.where(found > 0.5, 0.5 * (t_lo + t_hi) if bisect else t_hi, np.minimum(t_lo + dt, t_end))
    g = sample(t)
    hit = g <= 0.0
    return (np.where(hit, t_lo, t), np.where(hit, g_lo, g), np.where(hit, t, t_hi), np.where(hit, g, g_hi),
            np.where(hit, 1.0, found))


def pom_resolve(state, interpolate=True):
    """Ray parameter t* of the hit: the first sample under the surface (t_hi), or with `interpolate` the zero of
    g interpolated linearly between the last two samples."""
    t_lo, g_lo, t_hi, g_hi, _found = state
    if not interpolate:
        return t_hi
    denominator = g_lo - g_hi
    safe = np.where(denominator > 0.0, denominator, 1.0)
    fraction = np.where(denominator > 0.0, g_lo / safe, 0.0)
    return t_lo + (t_hi - t_lo) * fraction


def _check_counts(steps, refine):
    if int(steps) != steps or steps < 1:
        raise ParallaxError(f"steps must be a positive integer, got {steps}")
    if int(refine) != refine or refine < 0:
        raise ParallaxError(f"refine must be a non-negative integer, got {refine}")


def pom_hit(height, uv, view_ts, scale, uv_per_metre, steps=32, refine=5, variant="RELIEF", wrap=True,
            max_angle=POM_MAX_ANGLE):
    """The marched hit (see the contract): (uv (..., 2), covered (...) bool)."""
    _check_counts(steps, refine)
    check_variant(variant)
    uv = np.asarray(uv, dtype=np.float64)
    h = _height(height)
    ray = pom_ray(uv, view_ts, scale, uv_per_metre, max_angle)
    start, end = _marched_interval(ray, uv.shape[:-1], wrap)
    sample = _surface_gap(h, ray, float(scale), wrap)
    state = pom_step((start, np.zeros_like(start), end, np.zeros_like(start), np.zeros_like(start)), 0.0, sample,
                     end)  # the entry point: a hit there means the ray starts on a peak (or under a side)
    if not wrap:
        # A cut ray is marked as found at t = CUT_T: every later sample there misses, so t_hi stays (the nodes
        # carry no other value along the chain for it).
        cut = _cut(state[4] > 0.5, start, end)
        state = (state[0], state[1], np.where(cut, CUT_T, state[2]), state[3], np.where(cut, 1.0, state[4]))
    dt = (end - start) / steps
    for _ in range(int(steps)):
        state = pom_step(state, dt, sample, end)
    for _ in range(int(refine) if variant == "RELIEF" else 0):
        state = pom_step(state, dt, sample, end, bisect=True)
    hit_uv = ray.uv(pom_resolve(state, interpolate=variant != "STEEP"))
    if float(scale) == 0.0:
        hit_uv = uv  # no relief: bit for bit the surface's own UV
    return hit_uv, (state[4] > 0.5) & (state[2] > 0.5 * CUT_T)


def pom_uv(height, uv, view_ts, scale, uv_per_metre, steps=32, refine=5, variant="RELIEF", wrap=True,
           max_angle=POM_MAX_ANGLE):
    """Parallax occlusion mapping: the UV where the marched view ray meets the height field (see the contract)."""
    return pom_hit(height, uv, view_ts, scale, uv_per_metre, steps, refine, variant, wrap, max_angle)[0]


# -- the exact hit ----------------------------------------------------------------------------------------------

def _cell_crossings(origin, direction, texels, start, end):
    """t (P, K) where the ray crosses a texel-centre line of one axis inside (start, end); end where unused."""
    x0 = (origin + direction * start) * texels - 0.5
    x1 = (origin + direction * end) * texels - 0.5
    count = int(np.ceil(np.abs(x1 - x0).max(initial=0.0))) + 1
    forward = direction >= 0.0
    first = np.where(forward, np.floor(x0) + 1.0, np.floor(x0))
    lines = first[:, None] + np.where(forward, 1.0, -1.0)[:, None] * np.arange(count)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((lines + 0.5) / texels - origin[:, None]) / direction[:, None]
    inside = np.isfinite(t) & (t > start[:, None]) & (t < end[:, None])
    return np.where(inside, t, end[:, None])


def _first_root(ga, gm, gb):
    """Smallest s in [0, 1] where the quadratic through (0, ga), (1/2, gm), (1, gb) is <= 0; NaN where none."""
    a = 2.0 * ga - 4.0 * gm + 2.0 * gb
    b = 4.0 * gm - 3.0 * ga - gb
    c = ga
    roots = np.full(ga.shape + (2,), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.abs(a) <= 1e-12 * (np.abs(b) + np.abs(c))
        roots[..., 0] = np.where(linear, -c / b, np.nan)
        disc = b * b - 4.0 * a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (b + np.copysign(root, b))
        quadratic = ~linear & (disc >= 0.0)
        roots[..., 0] = np.where(quadratic, q / a, roots[..., 0])
        roots[..., 1] = np.where(quadratic, c / q, np.nan)
    valid = (roots >= 0.0) & (roots <= 1.0)
    first = np.min(np.where(valid, roots, np.inf), axis=-1)
    first = np.where(ga <= 0.0, 0.0, first)
    return np.where(np.isfinite(first), first, np.nan)


def first_hit(height, uv, view_ts, scale, uv_per_metre, wrap=True, max_angle=POM_MAX_ANGLE):
    """The exact first intersection of the POM ray with the bilinear height field: (uv (..., 2), covered (...)).

    Covered follows the march's rule (see the contract). A ray that never meets the surface returns its end.
    """
    uv = np.asarray(uv, dtype=np.float64)
    h = _height(height)
    shape = uv.shape[:-1]
    ray = pom_ray(uv.reshape(-1, 2), np.broadcast_to(view_ts, shape + (3,)).reshape(-1, 3), scale, uv_per_metre,
                  max_angle)
    start, tile_end = _marched_interval(ray, (len(ray.origin),), wrap)
    end = np.maximum(tile_end, start)
    rows, cols = h.shape
    breaks = np.concatenate([start[:, None],
                             _cell_crossings(ray.origin[:, 0], ray.direction[:, 0], cols, start, end),
                             _cell_crossings(ray.origin[:, 1], ray.direction[:, 1], rows, start, end),
                             end[:, None]], axis=1)
    breaks.sort(axis=1)
    a, b = breaks[:, :-1], breaks[:, 1:]
    gap = _surface_gap(h, Ray(ray.origin[:, None, :], ray.direction[:, None, :], ray.top, ray.span), float(scale),
                       wrap)
    s = _first_root(gap(a), gap(0.5 * (a + b)), gap(b))
    has_root = ~np.isnan(s)
    found = has_root.any(axis=1)
    segment = np.argmax(has_root, axis=1)
    rows_index = np.arange(len(segment))
    fraction = np.where(found, s[rows_index, segment], 1.0)
    t = a[rows_index, segment] + fraction * (b[rows_index, segment] - a[rows_index, segment])
    t = np.where(found, t, end)
    entry_hit = found & (segment == 0) & (fraction == 0.0)
    hit_uv = ray.uv(t)
    if float(scale) == 0.0:
        hit_uv = uv.reshape(-1, 2)
    covered = found if wrap else found & ~_cut(entry_hit, start, tile_end)
    return hit_uv.reshape(shape + (2,)), covered.reshape(shape)


def hit_error_texels(uv, reference_uv, shape):
    """Distance (...) in texels of an (H, W) map between two hit UVs."""
    rows, cols = shape
    d = np.asarray(uv, dtype=np.float64) - np.asarray(reference_uv, dtype=np.float64)
    return np.hypot(d[..., 0] * cols, d[..., 1] * rows)


# -- shading normals at the hit ---------------------------------------------------------------------------------

def _unit(vectors):
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def height_normal_ts(height, uv, scale, uv_per_metre, wrap=True):
    """Tangent-space unit normal (..., 3) of the bilinear height field at `uv`, from central differences over one
    texel (the height read half a texel either side along u and along v; the node group `bumplab_height_normal`)."""
    h = _height(height)
    rows, cols = h.shape
    uv = np.asarray(uv, dtype=np.float64)
    du, dv = np.array([0.5 / cols, 0.0]), np.array([0.0, 0.5 / rows])
    pu, pv = np.asarray(uv_per_metre, dtype=np.float64)
    slope_u = (sample_bilinear(h, uv + du, wrap) - sample_bilinear(h, uv - du, wrap)) * cols * pu * scale
    slope_v = (sample_bilinear(h, uv + dv, wrap) - sample_bilinear(h, uv - dv, wrap)) * rows * pv * scale
    return _unit(np.stack([-slope_u, -slope_v, np.ones_like(slope_u)], axis=-1))


def map_normal_ts(normal_map, uv, wrap=True):
    """A tangent-space normal map (H, W, 3), decoded to -1..1, row 0 the top, read bilinearly at `uv`; unit."""
    normal_map = np.asarray(normal_map, dtype=np.float64)
    if normal_map.ndim != 3 or normal_map.shape[-1] != 3:
        raise ParallaxError(f"normal_map must be (H, W, 3), got shape {normal_map.shape}")
    return _unit(np.stack([sample_bilinear(normal_map[..., i], uv, wrap) for i in range(3)], axis=-1))


# -- the step count for an accuracy -----------------------------------------------------------------------------

def march_length_texels(max_angle, scale, uv_per_metre, shape):
    """How many texels the POM ray crosses at `max_angle` degrees from the normal (the longest axis)."""
    rows, cols = shape
    return abs(float(scale)) * np.tan(np.radians(min(max_angle, POM_MAX_ANGLE))) * max(
        uv_per_metre[0] * cols, uv_per_metre[1] * rows)


@dataclass(frozen=True)
class StepCount:
    """What `steps_for_accuracy` found: `steps` reach `error_texels` (the quantile) <= the target when `reached`;
    otherwise `steps` is the most allowed and `error_texels` what it gives."""
    steps: int
    error_texels: float
    reached: bool
    march_texels: float


def steps_for_accuracy(height, scale, uv_per_metre, max_angle, variant="RELIEF", refine=5, target_texels=0.5,
                       quantile=99.0, wrap=True, max_steps=1024, rays=8192, seed=0, azimuth=None):
    """The fewest linear steps whose hit error stays under `target_texels` at the `quantile` at `max_angle`.

    The error is measured, not modelled: `rays` rays at `max_angle` degrees from the normal, at seeded uniform
    random UVs and azimuths (or all at `azimuth`, radians from +u towards +v, when the view's direction in the
    tangent plane is known: one direction across a relief can need more steps than the average over all of them),
    marched with the variant against `first_hit` on `height` itself, because how many
    samples a march needs depends on the relief it crosses (a ridge seen at a grazing angle is missed by a march
    coarser than the ray's chord through it, and the ray then hits something far behind), not only on the march
    length (`march_length_texels`). So the error is bimodal: nearly exact hits and a small share of misses, and
    the quantile sits on that share's edge. A count is accepted when the share of rays over the target is at most
    (100 - quantile) % less three standard errors of that share, so that it holds on rays it was not chosen on.
    The search doubles the count until one is accepted, then bisects against the count before it. `max_steps`
    bounds it (e.g. from Cycles' shader stack limit, `pom_texture_reads`). `error_texels` in the result is the
    quantile on the search rays.
    """
    check_variant(variant)
    _check_counts(1, refine)
    if not 0.0 < max_angle < 90.0:
        raise ParallaxError(f"max_angle must lie strictly between 0 and 90 degrees, got {max_angle}")
    if int(max_steps) != max_steps or max_steps < 1:
        raise ParallaxError(f"max_steps must be a positive integer, got {max_steps}")
    if not 0.0 < quantile < 100.0 or not target_texels > 0.0:
        raise ParallaxError(f"quantile must lie in (0, 100) and target_texels be positive, got {quantile}, "
                            f"{target_texels}")
    h = _height(height)
    rng = np.random.default_rng(seed)
    uv = rng.random((int(rays), 2))
    azimuth = rng.random(int(rays)) * 2.0 * np.pi if azimuth is None else np.full(int(rays), float(azimuth))
    angle = np.radians(max_angle)
    view = np.stack([np.sin(angle) * np.cos(azimuth), np.sin(angle) * np.sin(azimuth),
                     np.full_like(azimuth, np.cos(angle))], axis=-1)
    exact, _covered_exact = first_hit(h, uv, view, scale, uv_per_metre, wrap)
    march = float(march_length_texels(max_angle, scale, uv_per_metre, h.shape))
    allowed = 1.0 - quantile / 100.0
    allowed -= 3.0 * np.sqrt(allowed * (1.0 - allowed) / int(rays))

    def measured(steps):
        hit, _ = pom_hit(h, uv, view, scale, uv_per_metre, steps, refine, variant, wrap)
        error = hit_error_texels(hit, exact, h.shape)
        return float(np.mean(error > target_texels)) <= allowed, float(np.percentile(error, quantile))

    low, high = 0, 1
    accepted, high_error = measured(high)
    while not accepted:
        if high == max_steps:
            return StepCount(high, high_error, False, march)
        low, high = high, min(2 * high, int(max_steps))
        accepted, high_error = measured(high)
    while high - low > 1:
        middle = (low + high) // 2
        accepted, middle_error = measured(middle)
        if accepted:
            high, high_error = middle, middle_error
        else:
            low = middle
    return StepCount(high, high_error, True, march)


# -- self-shadowing ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ShadowRay:
    """The light's ray from the hit: uv(dz) = hit + shift * dz for dz from 0 (the surface at the hit, height
    `z_hit`) to `rise`, where it leaves the relief (its top) or, not tiling, the tile."""
    hit: np.ndarray  # (..., 2)
    shift: np.ndarray  # (..., 2) UV per metre of height towards the light
    z_hit: np.ndarray  # (...) metres
    rise: np.ndarray  # (...) metres


def shadow_ray(height, hit_uv, light_ts, scale, uv_per_metre, wrap=True, max_angle=POM_MAX_ANGLE):
    """The ray `pom_shadow` marches (see `ShadowRay`). It starts on the surface at the hit (the height read there,
    not the view ray's height, so the march's error does not lift it off the surface) and ends at the relief's
    top max(scale, 0), above which nothing occludes; not tiling, at the tile's edge too, since there is no relief
    beyond it. The light's direction is limited at `max_angle` as the view's is."""
    hit = np.asarray(hit_uv, dtype=np.float64)
    shift = uv_shift_per_metre(light_ts, uv_per_metre, max_angle)
    shift = np.broadcast_to(shift, hit.shape)
    z_hit = float(scale) * sample_bilinear(height, hit, wrap)
    rise = np.maximum(max(float(scale), 0.0) - z_hit, 0.0)
    if not wrap:
        # tile_interval of the ray hit + shift * rise * s, s in [0, 1]: where it leaves the tile.
        _start, end = tile_interval(Ray(hit, shift * rise[..., None], 0.0, 0.0))
        rise = rise * np.clip(end, 0.0, 1.0)
    return ShadowRay(hit, shift, z_hit, rise)


def shadow_step(state, dz, sample, z_hit, rise):
    """One self-shadow step (the node group `bumplab_pom_shadow_step`): `state` is (dz reached, occlusion), the
    probe rises by `dz`; `sample(dz)` is the surface height under the ray there. The occlusion is the largest
    height of the surface above the ray, each weighted by 1 - (dz_i - dz) / rise (Tatarchuk: nearer blockers
    count more; the first sample counts fully), never below 0."""
    reached, occlusion = state
    reached = reached + dz
    above = sample(reached) - (z_hit + reached)
    weight = 1.0 - np.divide(reached - dz, rise, out=np.zeros_like(rise), where=rise != 0.0)
    return reached, np.maximum(occlusion, above * weight)


def shadow_visibility(occlusion, scale, softness=0.0):
    """Visibility (...) of the light from the march's occlusion (metres): hard (McGuire), 0 where anything is above
    the ray, else 1; soft (Tatarchuk), 1 - occlusion / (softness * |scale|) clamped to [0, 1], so the shadow
    fades in over the first `softness` of the relief's height the blocker rises above the ray."""
    occlusion = np.asarray(occlusion, dtype=np.float64)
    if float(softness) <= 0.0 or float(scale) == 0.0:
        return np.where(occlusion > 0.0, 0.0, 1.0)
    return np.clip(1.0 - occlusion / (float(softness) * abs(float(scale))), 0.0, 1.0)


def _check_shadow(steps, softness):
    if int(steps) != steps or steps < 1:
        raise ParallaxError(f"shadow steps must be a positive integer, got {steps}")
    if not (np.isfinite(softness) and softness >= 0.0):
        raise ParallaxError(f"softness must be a finite number >= 0, got {softness}")


def pom_shadow(height, hit_uv, light_ts, scale, uv_per_metre, steps=16, softness=0.0, wrap=True,
               max_angle=POM_MAX_ANGLE):
    """The light's visibility (...) in [0, 1] at POM hits `hit_uv` (..., 2): `steps` equal steps from the surface at
    the hit up the light's ray (`shadow_ray`), the occlusion of `shadow_step`, then `shadow_visibility`. Exactly
    what the node chain computes; `shadowed_exact` is what it converges to as the steps grow (hard shadows)."""
    _check_shadow(steps, softness)
    h = _height(height)
    ray = shadow_ray(h, hit_uv, light_ts, scale, uv_per_metre, wrap, max_angle)
    dz = ray.rise / int(steps)

    def sample(reached):
        return float(scale) * sample_bilinear(h, ray.hit + ray.shift * reached[..., None], wrap)

    state = (np.zeros_like(ray.rise), np.zeros_like(ray.rise))
    for _ in range(int(steps)):
        state = shadow_step(state, dz, sample, ray.z_hit, ray.rise)
    return shadow_visibility(state[1], scale, softness)


def shadowed_exact(height, hit_uv, light_ts, scale, uv_per_metre, wrap=True, max_angle=POM_MAX_ANGLE,
                   tolerance_texels=1e-3):
    """True (...) where the relief hides the light from the surface at `hit_uv`: the light's ray arriving at the
    hit, followed down from the relief's top, meets the bilinear field (`first_hit`, exact) before it (more than
    `tolerance_texels` away). A slope facing away from the light is shadowed too: the ray is under the surface just
    before it reaches the hit."""
    h = _height(height)
    hit = np.asarray(hit_uv, dtype=np.float64)
    shift = uv_shift_per_metre(light_ts, uv_per_metre, max_angle)
    z_hit = float(scale) * sample_bilinear(h, hit, wrap)
    # The POM ray through (hit, z_hit) is uv0 + shift * z: the one first_hit follows for the "pixel" uv0.
    origin = hit - shift * z_hit[..., None]
    met, _covered = first_hit(h, origin, np.broadcast_to(light_ts, hit.shape[:-1] + (3,)), scale, uv_per_metre,
                              wrap, max_angle)
    return hit_error_texels(met, hit, h.shape) > tolerance_texels

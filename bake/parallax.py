"""Parallax offset and parallax occlusion mapping in numpy: the reference BumpLab's shader nodes are tested against.

Contract (every clause pinned by tests/test_parallax.py):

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
  finite. PARALLAX uses 45 degrees, which is Welsh's limit: the shift never exceeds the height itself.
- `parallax_uv` is Kaneko's offset: uv + shift * h(uv) * scale.
- `pom_uv` marches the ray from the top of the relief (max(scale, 0)) to its bottom (min(scale, 0)) with `steps`
  equal steps, then `refine` bisections of the last bracket, then interpolates linearly between the last two
  samples. The surface is hit where the ray height is at or below h * scale. Shader nodes cannot stop early, so
  exactly 1 + steps + refine samples are taken, each by the same step (`pom_step`), which the node chain mirrors.
  Scale 0 returns `uv` unchanged, bit for bit.
"""

import numpy as np

PARALLAX_MAX_ANGLE = 45.0  # degrees; Welsh's offset limiting
POM_MAX_ANGLE = 80.0  # degrees; beyond this the POM ray keeps the 80-degree slope


def pom_texture_reads(steps, refine):
    """Texture reads of one POM shading sample: the height at the start, one per step and per refinement,
    then the normal map at the shifted UV. Cycles' shader stack limits this on some versions."""
    return 1 + steps + refine + 1


class ParallaxError(ValueError):
    """Invalid input to the parallax reference (shapes, non-finite values, step counts)."""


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


def pom_step(state, dt, sample):
    """One march step, shared by the linear and the bisection phase (the node group `bumplab_pom_step`).

    `state` is (t_lo, g_lo, t_hi, g_hi, found); g(t) = ray height - surface height, hit where g <= 0. Until a hit
    the probe advances by `dt` (capped at the ray's end, t = 1); after it, the probe bisects [t_lo, t_hi].
    `sample(t)` returns g(t).
    """
    t_lo, g_lo, t_hi, g_hi, found = state
    t = np.where(found > 0.5, 0.5 * (t_lo + t_hi), np.minimum(t_lo + dt, 1.0))
    g = sample(t)
    hit = g <= 0.0
    return (np.where(hit, t_lo, t), np.where(hit, g_lo, g), np.where(hit, t, t_hi), np.where(hit, g, g_hi),
            np.where(hit, 1.0, found))


def pom_resolve(state):
    """Ray parameter t* between the last two samples, by linear interpolation of g."""
    t_lo, g_lo, t_hi, g_hi, _found = state
    denominator = g_lo - g_hi
    safe = np.where(denominator > 0.0, denominator, 1.0)
    fraction = np.where(denominator > 0.0, g_lo / safe, 0.0)
    return t_lo + (t_hi - t_lo) * fraction


def pom_uv(height, uv, view_ts, scale, uv_per_metre, steps=32, refine=5, wrap=True, max_angle=POM_MAX_ANGLE):
    """Parallax occlusion mapping: the UV where the view ray first meets the height field (see the contract)."""
    if int(steps) != steps or steps < 1:
        raise ParallaxError(f"steps must be a positive integer, got {steps}")
    if int(refine) != refine or refine < 0:
        raise ParallaxError(f"refine must be a non-negative integer, got {refine}")
    uv = np.asarray(uv, dtype=np.float64)
    h = _height(height)
    shift = uv_shift_per_metre(view_ts, uv_per_metre, max_angle)
    scale = float(scale)
    top, span = max(scale, 0.0), abs(scale)

    def ray_uv(t):
        return uv + shift * (top - t * span)[..., None]

    def sample(t):
        return (top - t * span) - scale * sample_bilinear(h, ray_uv(t), wrap)

    zeros = np.zeros(uv.shape[:-1])
    state = (zeros, zeros, zeros + 1.0, zeros, zeros)
    state = pom_step(state, 0.0, sample)  # the entry point: a hit there means the ray starts on a peak
    for _ in range(int(steps) + int(refine)):
        state = pom_step(state, 1.0 / steps, sample)
    return ray_uv(pom_resolve(state))

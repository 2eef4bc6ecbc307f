"""Blinn's bump mapping (1978) in numpy: the reference the Bump technique is measured against.

Contract
--------
``blinn_normal(normal, dp_du, dp_dv, db_du, db_dv)``

- ``normal`` (..., 3): the unperturbed shading normal N (any non-zero length; n = N / |N|).
- ``dp_du``, ``dp_dv`` (..., 3): the surface's derivatives P_u, P_v, in length units per UV unit.
- ``db_du``, ``db_dv`` (...): the height's derivatives B_u, B_v per UV unit, the height B in the same length
  units as P: the bumped surface is P + B n, so B is an offset in world (or object) units, not in texture units.
- All vectors in one space (world, or object space of an unscaled object); any float dtype, broadcast together.
- Result (..., 3) float32 unit normals N' in that space.

Formula. Blinn, "Simulation of Wrinkled Surfaces" (SIGGRAPH 1978): with N = P_u x P_v,

    N' = N + D,    D = B_u (n x P_v) - B_v (n x P_u),

the normal of P + B n to first order in B (the term B n_u of the curving normal is dropped, as Blinn does).
Written per unit of the normal, N' / |N| = n + D / |P_u x P_v|. Two generalisations keep it right where a
renderer needs it, and reduce to Blinn's formula when n is the geometric normal of an unmirrored UV map:

- smooth shading: n is the interpolated normal, not P_u x P_v / |P_u x P_v|; the area |P_u x P_v| becomes
  det = n . (P_u x P_v), the area projected onto the shading plane;
- mirrored UVs (det < 0): N' = normalize(|det| n + sign(det) D), so N' keeps the side of n.

Where det = 0 (no UV area, or n in the plane of P_u and P_v) the result is n (zero only for a zero normal).
This is what Cycles' Bump node computes (Strength 1, Distance 1, ``svm_node_set_bump``): Mikkelsen's surface gradient,
``|det| n - sign(det) surfgrad``, with screen-space differentials in place of u and v; the formula does not
depend on the parametrisation, so the two agree up to how each takes the height's derivatives.

``bump_normals(height, frames, scale=1.0, filter="central", wrap=True, fill=(0, 0, 1))``

- ``height`` (H, W) real, row 0 the top of the image (v = 1), as ``bake.normals.height_to_normal`` takes it;
  ``height * scale`` is B in object units.
- ``frames``: ``bake.spaces.TexelFrames`` of the same (H, W): per texel the interpolated shading normal, and
  the covering triangle's P_u and P_v (``frames.raster.dp_du``, ``dp_dv``).
- B_u and B_v per UV unit are the slopes of ``height_to_normal`` with texel size (1 / W, 1 / H) in UV units,
  with its ``filter`` and ``wrap`` (the filters, the border rule and the sign of v are defined there).
- Result (H, W, 3) float32 unit object-space normals; texels outside every island are ``fill``.
- Invalid input raises ``BumpError`` (or ``NormalMapError`` from the slope filter).
"""

import numpy as np

from ..errors import BumpLabError
from .normals import height_to_normal

__all__ = ("BumpError", "blinn_normal", "bump_normals")


class BumpError(BumpLabError, ValueError):
    """Invalid input to the bump reference (shapes, non-finite values)."""


def _finite(name, value):
    arr = np.asarray(value, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise BumpError(f"{name} contains NaN or infinite values")
    return arr


def _unit(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def blinn_normal(normal, dp_du, dp_dv, db_du, db_dv):
    """Blinn's perturbed normal N' = N + D; see the module docstring."""
    n = _unit(_finite("normal", normal))
    dp_du = _finite("dp_du", dp_du)
    dp_dv = _finite("dp_dv", dp_dv)
    db_du = _finite("db_du", db_du)[..., None]
    db_dv = _finite("db_dv", db_dv)[..., None]
    for name, arr in (("normal", n), ("dp_du", dp_du), ("dp_dv", dp_dv)):
        if arr.shape[-1:] != (3,):
            raise BumpError(f"{name} must have shape (..., 3), got {arr.shape}")
    det = np.einsum("...i,...i->...", n, np.cross(dp_du, dp_dv))[..., None]
    d = db_du * np.cross(n, dp_dv) - db_dv * np.cross(n, dp_du)
    perturbed = np.abs(det) * n + np.sign(det) * d
    return np.where(det != 0, _unit(perturbed), n).astype(np.float32)


def bump_normals(height, frames, scale=1.0, filter="central", wrap=True, fill=(0.0, 0.0, 1.0)):
    """Blinn's bump of a height map on a mesh's texels, in object space; see the module docstring."""
    rows, cols = frames.raster.shape
    height = np.asarray(height)
    if height.shape != (rows, cols):
        raise BumpError(f"height must have the frames' shape {(rows, cols)}, got {height.shape}")
    fill = np.asarray(fill, dtype=np.float64)
    if fill.shape != (3,) or not np.isfinite(fill).all() or not np.linalg.norm(fill) > 0:
        raise BumpError(f"fill must be a finite non-zero 3-vector, got {fill!r}")
    # (-B_u, -B_v, 1) normalised, per UV unit: the slope filter's normal with one UV unit as its length unit.
    slope = height_to_normal(height, texel_size=(1.0 / cols, 1.0 / rows), scale=scale, filter=filter, wrap=wrap)
    inside = frames.inside
    triangle = frames.raster.triangle[inside]
    s = slope[inside].astype(np.float64)
    out = np.empty((rows, cols, 3), np.float32)
    out[...] = fill / np.linalg.norm(fill)
    out[inside] = blinn_normal(frames.normal[inside], frames.raster.dp_du[triangle],
                               frames.raster.dp_dv[triangle], -s[:, 0] / s[:, 2], -s[:, 1] / s[:, 2])
    return out

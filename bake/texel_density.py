"""World size of a texel from a mesh's UV layout (numpy only, no bpy).

Contract
--------
``texel_size(corners, uvs, resolution)``

* ``corners``: ``(T, 3, 3)`` world-space positions of each triangle's corners (metres,
  object transform already applied); ``uvs``: ``(T, 3, 2)`` their UVs; ``resolution``:
  the image's ``(W, H)`` in texels.
* Per triangle, the UV Jacobian: with world edges e1 = p1 − p0, e2 = p2 − p0 and UV
  edges d1, d2, solve ``[e1 e2] = [∂p/∂u ∂p/∂v] · [d1 d2]``. ``|∂p/∂u| / W`` is the
  world length of one texel step along +u (columns) on that face, ``|∂p/∂v| / H`` along
  +v (rows, upwards); these are ``sx`` and ``sy``, measured separately, so a plane
  stretched 2:1 in UV gives sx ≠ sy.
* The face's texel density is ``sqrt(world area / UV area) / sqrt(W·H)`` metres per
  texel (its geometric-mean texel size).
* Result: the world-area-weighted median of the per-face ``sx`` and ``sy``; faces whose
  UV area (or world area) is zero, relative to the layout's size, are skipped.
* Variation: ``ratio`` = weighted 98th / 2nd percentile of the per-face density (a few
  slivers do not count); ``warning`` is a text when ``ratio > MAX_RATIO`` (2), since then
  one height scale in metres cannot mean the same everywhere on the mesh.
* NaN or infinite corners or UVs, or no usable face, raise ``TexelDensityError`` saying which: no
  face with world area, none with UV area (not unwrapped), or none with both.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import BumpLabError

MAX_RATIO = 2.0
# Faces below this fraction of the median UV (or world) area count as degenerate.
_DEGENERATE = 1e-9


class TexelDensityError(BumpLabError, ValueError):
    """The UV layout gives no texel size (no faces with both world and UV area)."""


@dataclass(frozen=True)
class TexelDensity:
    sx: float
    sy: float
    ratio: float
    faces_used: int
    faces_skipped: int
    warning: str | None

    @property
    def texel_size(self):
        return (self.sx, self.sy)


def weighted_quantile(values, weights, q):
    """The value below which a share `q` of the total weight lies (the smallest such value)."""
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    index = np.searchsorted(cumulative, q * cumulative[-1], side="left")
    return float(values[order][min(index, len(values) - 1)])


def texel_size(corners, uvs, resolution):
    """Texel size ``(sx, sy)`` in metres from triangles; see the module docstring."""
    corners = np.asarray(corners, dtype=np.float64)
    uvs = np.asarray(uvs, dtype=np.float64)
    width, height = (int(v) for v in resolution)
    if width < 1 or height < 1:
        raise TexelDensityError(f"resolution must be positive, got {resolution!r}")
    if corners.ndim != 3 or corners.shape[1:] != (3, 3):
        raise TexelDensityError(f"corners must be (T, 3, 3), got {corners.shape}")
    if uvs.shape != corners.shape[:2] + (2,):
        raise TexelDensityError(f"uvs must be (T, 3, 2) matching corners, got {uvs.shape}")
    if len(corners) == 0:
        raise TexelDensityError("the mesh has no faces")
    for name, values in (("vertex positions", corners), ("UVs", uvs)):
        broken = int(np.count_nonzero(~np.isfinite(values).all(axis=(1, 2))))
        if broken:
            raise TexelDensityError(f"{broken} of {len(corners)} triangles have NaN or infinite {name}")

    e1 = corners[:, 1] - corners[:, 0]
    e2 = corners[:, 2] - corners[:, 0]
    d1 = uvs[:, 1] - uvs[:, 0]
    d2 = uvs[:, 2] - uvs[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]  # twice the signed UV area
    world_area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    uv_area = 0.5 * np.abs(det)

    finite = np.isfinite(world_area) & np.isfinite(uv_area)
    positive = finite & (uv_area > 0) & (world_area > 0)
    if positive.any():
        usable = positive & (uv_area > _DEGENERATE * np.median(uv_area[positive]))
        usable &= world_area > _DEGENERATE * np.median(world_area[positive])
    else:
        usable = positive
    if not usable.any():
        if not (finite & (uv_area > 0)).any():
            raise TexelDensityError("no face has any area in the UV map (is the mesh UV-unwrapped?)")
        if not (finite & (world_area > 0)).any():
            raise TexelDensityError("no face has any area in the world (are all its vertices in one place or "
                                    "on one line?)")
        raise TexelDensityError("no face has both world area and UV area (is the mesh UV-unwrapped?)")

    # [∂p/∂u ∂p/∂v] = [e1 e2] · inverse([d1 d2]); inverse = [[d2y, −d2x], [−d1y, d1x]] / det.
    det_u = det[usable][:, None]
    e1u, e2u, d1u, d2u = e1[usable], e2[usable], d1[usable], d2[usable]
    dp_du = (e1u * d2u[:, 1:2] - e2u * d1u[:, 1:2]) / det_u
    dp_dv = (e2u * d1u[:, 0:1] - e1u * d2u[:, 0:1]) / det_u
    face_sx = np.linalg.norm(dp_du, axis=1) / width
    face_sy = np.linalg.norm(dp_dv, axis=1) / height
    weights = world_area[usable]
    density = np.sqrt(weights / uv_area[usable]) / np.sqrt(width * height)

    sx = weighted_quantile(face_sx, weights, 0.5)
    sy = weighted_quantile(face_sy, weights, 0.5)
    low = weighted_quantile(density, weights, 0.02)
    high = weighted_quantile(density, weights, 0.98)
    ratio = high / low
    warning = None
    if ratio > MAX_RATIO:
        warning = (
            f"texel density varies {ratio:.1f}x across faces (more than {MAX_RATIO:g}x): "
            f"one height scale in metres will look different on different parts of the mesh; "
            f"using the median texel size {sx:.4g} x {sy:.4g} m"
        )
    used = int(usable.sum())
    return TexelDensity(sx, sy, ratio, used, len(corners) - used, warning)

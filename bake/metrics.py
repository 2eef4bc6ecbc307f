"""Image-space error metrics between a render and its reference (no bpy).

Contract
--------
* Passes are float arrays with row 0 the top of the image: normals ``(H, W, 3)`` (any length; they are
  normalized here), colours ``(H, W, C)`` linear, alpha ``(H, W)`` in 0..1, depth ``(H, W)`` in metres.
* "Covered" means alpha above ``COVERAGE_THRESHOLD``; the normal and depth metrics use only pixels that both
  images cover, so a silhouette difference shows up once, in the IoU, not again as a huge normal error.
* Angles are computed in float64 with atan2(|a x b|, a . b), which stays exact near 0 degrees where
  arccos of a rounded dot product cannot resolve hundredths of a degree.
* A metric with nothing to measure (no pixel covered by both) is ``None``, never NaN. Identical colour
  images have a PSNR of ``math.inf``.
"""

import math

import numpy as np

from ..errors import BumpLabError

COVERAGE_THRESHOLD = 0.5


class MetricError(BumpLabError, ValueError):
    """Inputs that cannot be compared (shape mismatch, NaN)."""


def _as_float64(name, array, ndim):
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != ndim:
        raise MetricError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise MetricError(f"{name} contains NaN or infinite values")
    return array


def _same_shape(a, b, what):
    a, b = (x if isinstance(x, tuple) else x.shape for x in (a, b))
    if a != b:
        raise MetricError(f"{what}: shapes differ, {a} against {b}")


def coverage(alpha, threshold=COVERAGE_THRESHOLD):
    return _as_float64("alpha", alpha, 2) > threshold


def angle_between_deg(a, b):
    """Per-pixel angle in degrees between two (..., 3) vector fields; 0 where either vector is zero."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("...i,...i->...", a, b)
    angle = np.degrees(np.arctan2(cross, dot))
    zero = (np.linalg.norm(a, axis=-1) == 0) | (np.linalg.norm(b, axis=-1) == 0)
    return np.where(zero, 0.0, angle)


def normal_error_deg(normals, reference, mask):
    """Mean and 95th percentile of the shading-normal angle over `mask`; (None, None) when empty."""
    normals = _as_float64("normals", normals, 3)
    reference = _as_float64("reference normals", reference, 3)
    _same_shape(normals, reference, "normals")
    angles = angle_between_deg(normals[mask], reference[mask])
    if angles.size == 0:
        return None, None
    return float(angles.mean()), float(np.percentile(angles, 95))


def mean_abs_diff(colour, reference):
    colour = _as_float64("colour", colour, 3)
    reference = _as_float64("reference colour", reference, 3)
    _same_shape(colour, reference, "colour")
    return float(np.abs(colour - reference).mean())


def psnr_db(colour, reference, peak=1.0):
    """Peak signal-to-noise ratio in dB of colours clipped to 0..peak (display range)."""
    colour = np.clip(_as_float64("colour", colour, 3), 0.0, peak)
    reference = np.clip(_as_float64("reference colour", reference, 3), 0.0, peak)
    _same_shape(colour, reference, "colour")
    mse = float(np.mean((colour - reference) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(peak * peak / mse)


def silhouette_iou(alpha, reference_alpha):
    """Intersection over union of the covered pixels; 1.0 when neither covers anything."""
    covered = coverage(alpha)
    reference = coverage(reference_alpha)
    _same_shape(covered, reference, "alpha")
    union = np.count_nonzero(covered | reference)
    if union == 0:
        return 1.0
    return np.count_nonzero(covered & reference) / union


def depth_error(depth, reference_depth, mask):
    """Mean |dZ| in metres over `mask`; None when empty."""
    depth = _as_float64("depth", depth, 2)
    reference_depth = _as_float64("reference depth", reference_depth, 2)
    _same_shape(depth, reference_depth, "depth")
    if not mask.any():
        return None
    return float(np.abs(depth[mask] - reference_depth[mask]).mean())


def compare_passes(test, reference):
    """All metrics of one render against the reference.

    `test` and `reference` are dicts with "combined" (H, W, 3|4), "alpha" (H, W), "normal" (H, W, 3) and
    "depth" (H, W). Returns the keys used in report.json.
    """
    for name in ("combined", "alpha", "normal", "depth"):
        _same_shape(np.shape(test[name]), np.shape(reference[name]), name)
    both = coverage(test["alpha"]) & coverage(reference["alpha"])
    mean_deg, p95_deg = normal_error_deg(test["normal"], reference["normal"], both)
    colour, colour_ref = test["combined"][..., :3], reference["combined"][..., :3]
    return {
        "normal_err_mean_deg": mean_deg,
        "normal_err_p95_deg": p95_deg,
        "psnr_db": psnr_db(colour, colour_ref),
        "mad": mean_abs_diff(colour, colour_ref),
        "silhouette_iou": silhouette_iou(test["alpha"], reference["alpha"]),
        "depth_err": depth_error(test["depth"], reference["depth"], both),
    }


def _eroded(mask):
    """Pixels whose 4 neighbours are in `mask` too; beyond the image border counts as in."""
    padded = np.pad(mask, 1, mode="edge")
    return mask & padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]


def texture_shift_px(uv, reference_uv, flat_uv, mask, q=95):
    """The `q`th percentile over `mask` of how many pixels the texture is misplaced: the UV difference to the
    reference mapped to the screen through the flat surface's UV Jacobian (from `flat_uv`, the same surface
    without height). UVs are (H, W, 2), row 0 the top. None when no pixel can be measured."""
    uv, reference_uv, flat_uv = (np.asarray(a, dtype=np.float64) for a in (uv, reference_uv, flat_uv))
    _same_shape(uv, reference_uv, "uv")
    _same_shape(uv, flat_uv, "uv")
    du_dy, du_dx = np.gradient(flat_uv[..., 0])
    dv_dy, dv_dx = np.gradient(flat_uv[..., 1])
    det = du_dx * dv_dy - du_dy * dv_dx
    usable = _eroded(np.asarray(mask, dtype=bool)) & (np.abs(det) > 1e-12)
    if not usable.any():
        return None
    delta = (uv - reference_uv)[usable]
    a, b, c, d, det = du_dx[usable], du_dy[usable], dv_dx[usable], dv_dy[usable], det[usable]
    dx = (d * delta[:, 0] - b * delta[:, 1]) / det  # inverse of [[a, b], [c, d]]
    dy = (a * delta[:, 1] - c * delta[:, 0]) / det
    return float(np.percentile(np.hypot(dx, dy), q))


def silhouette_shift_px(alpha, reference_alpha):
    """Mean distance in pixels between two outlines: pixels covered by one and not the other, per pixel of the
    reference's outline (the image border is no outline). 0 when the reference has no outline."""
    covered, reference = coverage(alpha), coverage(reference_alpha)
    _same_shape(covered, reference, "alpha")
    outline = np.count_nonzero(reference & ~_eroded(reference))
    if outline == 0:
        return 0.0
    return np.count_nonzero(covered ^ reference) / outline

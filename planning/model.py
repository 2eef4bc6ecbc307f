"""The error model and the choice of technique (numpy only).

Contract
--------
Every error is in pixels of the rendered image.

* A point P of the flat surface with unit normal n, lifted by the height amplitude A, moves on screen by
  ``raw = |project(P + A n) - project(P)|``; that is where a normal or bump map draws the texture at P wrong
  (they ignore parallax), and at a silhouette it is how far the outline moves.
* `view_stats` turns one camera at one frame (triangles, silhouette segments and normals in camera space)
  into a `ViewStats`: visibility, distance, projected texel and height in pixels, the view-angle
  distribution over the visible surface (weighted by screen area), and the predicted error of every
  technique's parts.
* Predicted errors (constants in `CALIBRATION`, fitted on the probe renders of tests/test_plan_measured.py):
  - NORMAL / BUMP: ``k_flat * raw``; no silhouette: ``k_silhouette * silhouette`` (the worst outline point
    against the measured mean shift of the outline).
  - PARALLAX: Kaneko's offset is exact for a constant height and limited at 45 degrees, so the residual is
    ``k_parallax * raw * (max(0, 1 - cot(theta)) + G)`` with G the share of the amplitude the height changes
    over the offset (its slope); no silhouette.
  - POM with n steps: ``k_flat * raw * max(0, 1 - tan(80 deg) / tan(theta)) + k_pom * raw / n`` (the slope
    limit, then the march); no silhouette.
  - DISPLACEMENT at level L: the edges' screen length left after L Simple subdivisions,
    ``k_displacement * edge_px / 2**L``, never more than NORMAL's error. Levels beyond one edge per height
    texel buy nothing, so the level stops there (the projected texel size caps it).
* `choose` takes the worst view (every camera, every frame) and returns the cheapest technique in the order
  NORMAL < PARALLAX < POM < DISPLACEMENT whose error is under the budget; NONE when no view sees the object or
  the height amplitude is zero; DISPLACEMENT at its highest level when nothing meets the budget.
"""

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..bake.parallax import POM_MAX_ANGLE, pom_texture_reads
from ..bake.texel_density import weighted_quantile
from . import frustum

TECHNIQUES = ("NONE", "NORMAL", "PARALLAX", "POM", "DISPLACEMENT")
POM_REFINE = 5
MIN_STEPS, MAX_STEPS = 4, 64
MAX_LEVEL = 8  # each level quadruples the faces
MIN_SCREEN_AREA = 1e-3  # square pixels: a piece smaller than this is not seen

# Fitted on the probe renders of tests/test_plan_measured.py (Blender 4.5, 96x72 px): measured over
# predicted was 0.57-0.86 for flat shading, 0.30-0.34 for parallax, 0.13 for the outline, at most 0.075 for
# displacement; POM's march measured 0 px from 4 steps on, so k_pom is a conservative guess.
CALIBRATION = {"flat": 0.9, "silhouette": 0.15, "parallax": 0.35, "pom": 0.5, "displacement": 0.08}


@dataclass
class HeightStats:
    """What the model needs of the height map: the amplitude in metres and its slope."""
    amplitude_m: float
    slope: float  # 95th percentile of |grad h| per texel, as a share of the amplitude


def height_stats(height, scale):
    """HeightStats of a (H, W) height (0..1) at `scale` metres: displaced heights are h * scale."""
    height = np.asarray(height, dtype=np.float64)
    peak = float(np.max(np.abs(height))) if height.size else 0.0
    amplitude = abs(float(scale)) * peak
    if peak == 0.0 or height.size < 4:
        return HeightStats(amplitude, 0.0)
    gy, gx = np.gradient(height)
    slope = float(np.percentile(np.hypot(gx, gy), 95)) / peak
    return HeightStats(amplitude, slope)


@dataclass
class ViewStats:
    camera: str
    frame: int
    visible: bool
    screen_px: float = 0.0  # covered area, square pixels (overlaps counted twice)
    distance_m: float = math.inf  # nearest visible point
    px_per_m: float = 0.0  # at the nearest visible point
    texel_px: float = 0.0
    height_px: float = 0.0
    theta_p50_deg: float = 0.0
    theta_p95_deg: float = 0.0
    raw_px: float = 0.0  # worst shift of the amplitude over the visible surface
    parallax_px: float = 0.0
    pom_limit_px: float = 0.0  # the part of POM's error no step count removes (beyond 80 degrees)
    silhouette_px: float = 0.0
    edge_px: float = 0.0  # mean mesh edge at the nearest point, pixels
    edge_texels: float = 0.0  # mean mesh edge in height texels
    inside: bool = False  # the camera sits inside the object's bounds


def _shift(view, points, normals, amplitude):
    lifted = frustum.project(view, points + amplitude * normals)
    return np.linalg.norm(lifted - frustum.project(view, points), axis=-1)


def _cos_theta(view, points, normals):
    """|cos| of the angle between the surface normal and the direction to the eye."""
    if view.ortho:
        to_eye = np.broadcast_to(np.array([0.0, 0.0, 1.0]), points.shape)
    else:
        to_eye = -points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-12)
    return np.clip(np.abs(np.einsum("...i,...i->...", normals, to_eye)), 1e-6, 1.0)


def view_stats(view, triangles, normals, heights, *, texel_m, mean_edge_m, silhouettes=None, camera="",
               frame=0, inside=False, calibration=CALIBRATION):
    """ViewStats for triangles (T, 3, 3) and unit normals (T, 3) in camera space.

    `heights` is a HeightStats; `silhouettes` (a, b, normals), each (S, 3): the mesh's outline edges at
    this view (boundary edges and edges between front- and back-facing faces) with their normals."""
    polys, counts, source = frustum.clip_polygons(view, triangles)
    area = frustum.screen_area(view, polys, counts)
    seen = area > MIN_SCREEN_AREA
    if not seen.any():
        return ViewStats(camera, frame, False, inside=inside)
    polys, counts, source, area = polys[seen], counts[seen], source[seen], area[seen]
    valid = np.arange(polys.shape[1])[None, :] < counts[:, None]
    points = polys[valid]  # every clipped vertex
    point_normals = np.repeat(normals[source], counts, axis=0)
    depth = -points[:, 2] if not view.ortho else np.linalg.norm(points, axis=1)
    px_per_m = view.focal_px / np.maximum(-points[:, 2], 1e-9) if not view.ortho else \
        np.full(len(points), view.focal_px)
    nearest = int(np.argmax(px_per_m))
    amplitude = heights.amplitude_m
    cos = _cos_theta(view, points, point_normals)
    tan = np.sqrt(1.0 - cos * cos) / cos
    raw = _shift(view, points, point_normals, amplitude)
    # Parallax: the offset limit leaves (1 - cot theta) of the shift beyond 45 degrees; the height's slope over
    # the offset leaves the rest.
    offset_texels = amplitude * np.minimum(tan, 1.0) / max(texel_m, 1e-12)
    gradient = np.minimum(1.0, heights.slope * offset_texels)
    beyond = np.maximum(0.0, 1.0 - 1.0 / np.maximum(tan, 1e-12))
    parallax = calibration["parallax"] * raw * (beyond + gradient)
    pom_limit = calibration["flat"] * raw * np.maximum(
        0.0, 1.0 - math.tan(math.radians(POM_MAX_ANGLE)) / np.maximum(tan, 1e-12))
    # Angles over the visible surface, weighted by screen area: at each piece's centroid and, for the spread
    # across one large polygon (a floor of one quad), at its clipped corners.
    centroid = (polys * valid[..., None]).sum(axis=1) / counts[:, None]
    theta = np.degrees(np.arccos(np.concatenate([_cos_theta(view, centroid, normals[source]), cos])))
    theta_weights = np.concatenate([area, np.repeat(area / counts, counts)])
    silhouette = 0.0
    if silhouettes is not None and len(silhouettes[0]):
        a, b, inside_mask = frustum.clip_segments(view, silhouettes[0], silhouettes[1])
        if inside_mask.any():
            ends = np.concatenate([a[inside_mask], b[inside_mask]])
            edge_normals = np.concatenate([silhouettes[2][inside_mask]] * 2)
            silhouette = float(_shift(view, ends, edge_normals, amplitude).max())
    return ViewStats(
        camera, frame, True, screen_px=float(area.sum()), distance_m=float(depth.min()),
        px_per_m=float(px_per_m[nearest]), texel_px=float(texel_m * px_per_m[nearest]),
        height_px=float(amplitude * px_per_m[nearest]),
        theta_p50_deg=weighted_quantile(theta, theta_weights, 0.5),
        theta_p95_deg=weighted_quantile(theta, theta_weights, 0.95),
        raw_px=float(raw.max()), parallax_px=float(parallax.max()), pom_limit_px=float(pom_limit.max()),
        silhouette_px=silhouette, edge_px=float(mean_edge_m * px_per_m[nearest]),
        edge_texels=float(mean_edge_m / max(texel_m, 1e-12)), inside=inside)


def technique_errors(stats, *, steps=None, level=None, calibration=CALIBRATION):
    """Predicted error in pixels of each technique at one view (POM at `steps`, displacement at `level`)."""
    silhouette = calibration["silhouette"] * stats.silhouette_px
    flat = max(calibration["flat"] * stats.raw_px, silhouette)
    errors = {"NORMAL": flat, "PARALLAX": max(stats.parallax_px, silhouette)}
    if steps:
        errors["POM"] = max(stats.pom_limit_px + calibration["pom"] * stats.raw_px / steps, silhouette)
    if level is not None:
        errors["DISPLACEMENT"] = min(flat, calibration["displacement"] * stats.edge_px / 2 ** level)
    return errors


@dataclass
class Choice:
    technique: str
    params: dict
    predicted_px: float
    reason: str
    worst: dict = field(default_factory=dict)  # the deciding view's statistics
    views: int = 0


def _worst(views, key):
    return max(views, key=lambda v: getattr(v, key))


def _where(view):
    return f"camera '{view.camera}' at frame {view.frame}"


def predictions(views, budget_px=0.5, *, max_steps=MAX_STEPS, calibration=CALIBRATION):
    """Every technique's predicted error over the visible views, with its parameters for this budget:
    {"NORMAL": {"error_px"}, "PARALLAX": ..., "POM": {"steps", "refine", "error_px"},
    "DISPLACEMENT": {"subdivision", "error_px"}}. POM's steps come from the largest parallax in pixels."""
    seen = [v for v in views if v.visible]

    def over(technique, **kwargs):
        return max(technique_errors(v, calibration=calibration, **kwargs)[technique] for v in seen)

    limit = max(v.pom_limit_px for v in seen)
    raw = max(v.raw_px for v in seen)
    room = budget_px - limit
    steps = max_steps if room <= 0 else min(max(math.ceil(calibration["pom"] * raw / room), MIN_STEPS), max_steps)
    level, level_error = displacement_level(seen, budget_px, calibration)
    return {"NORMAL": {"error_px": over("NORMAL")}, "PARALLAX": {"error_px": over("PARALLAX")},
            "POM": {"steps": steps, "refine": POM_REFINE, "error_px": over("POM", steps=steps)},
            "DISPLACEMENT": {"subdivision": level, "error_px": level_error}}


def choose(views, heights, budget_px=0.5, *, max_steps=MAX_STEPS, calibration=CALIBRATION):
    """The cheapest technique for one object over all its views; see the module docstring."""
    seen = [v for v in views if v.visible]
    frames = sorted({v.frame for v in views})
    span = f"frames {frames[0]}-{frames[-1]}" if len(frames) > 1 else f"frame {frames[0]}" if frames else "no frame"
    if not seen:
        return Choice("NONE", {}, 0.0, f"no camera sees it in {span}, so nothing is set up", views=len(views))
    if heights.amplitude_m == 0.0:
        return Choice("NONE", {}, 0.0, "the height scale (or the height map) is zero, so no technique is needed",
                      views=len(views))
    inside = " (a camera is inside its bounds)" if any(v.inside for v in seen) else ""
    worst_raw = _worst(seen, "raw_px")
    worst = dict(asdict(worst_raw))
    predicted = predictions(seen, budget_px, max_steps=max_steps, calibration=calibration)
    worst["predictions"] = predicted
    normal = predicted["NORMAL"]["error_px"]
    parallax = predicted["PARALLAX"]["error_px"]
    pom = predicted["POM"]
    displacement = predicted["DISPLACEMENT"]
    silhouette = max(calibration["silhouette"] * v.silhouette_px for v in seen)
    raw = max(v.raw_px for v in seen)
    if normal <= budget_px:
        return Choice("NORMAL", {}, normal, f"a normal map suffices: the height moves it at most {normal:.2f} px "
                      f"(budget {budget_px:g}), worst at {_where(worst_raw)}{inside}", worst, len(views))
    if parallax <= budget_px:
        return Choice("PARALLAX", {}, parallax, f"parallax offset leaves {parallax:.2f} px of the "
                      f"{normal:.2f} px shift, worst at {_where(worst_raw)}{inside}", worst, len(views))
    if pom["error_px"] <= budget_px:
        return Choice("POM", {"steps": pom["steps"], "refine": pom["refine"]}, pom["error_px"],
                      f"parallax up to {raw:.1f} px at {_where(worst_raw)} needs occlusion: {pom['steps']} steps "
                      f"leave {pom['error_px']:.2f} px{inside}", worst, len(views))
    level, level_error = displacement["subdivision"], displacement["error_px"]
    worst_sil = _worst(seen, "silhouette_px")
    why = (f"the silhouette moves {silhouette:.2f} px at {_where(worst_sil)}" if silhouette > budget_px else
           f"no shading technique gets the {normal:.1f} px parallax at {_where(worst_raw)} under {budget_px:g} px")
    over_budget = "" if level_error <= budget_px else f" (still over budget: more levels than {level} would " \
        f"go below one edge per height texel)" if level < MAX_LEVEL else f" (still over budget at level {level})"
    return Choice("DISPLACEMENT", {"subdivision": level}, level_error,
                  f"{why}: displacement at subdivision level {level} leaves {level_error:.2f} px{over_budget}"
                  f"{inside}", worst, len(views))


def displacement_level(views, budget_px, calibration=CALIBRATION):
    """(level, predicted error): the lowest Simple subdivision level under the budget over the visible views,
    no higher than one edge per height texel (and MAX_LEVEL)."""
    seen = [v for v in views if v.visible]
    useful = max(1, min(MAX_LEVEL, math.ceil(math.log2(max(max(v.edge_texels for v in seen), 2.0)))))
    for level in range(1, useful + 1):
        error = max(technique_errors(v, level=level, calibration=calibration)["DISPLACEMENT"] for v in seen)
        if error <= budget_px:
            break
    return level, error


COST_READS = {"NONE": 0, "NORMAL": 1, "PARALLAX": 3}


def cost_proxy(technique, params, triangles):
    """(texture reads per shading sample, triangles rendered): a cost that, unlike render time, does not vary
    from run to run. It orders two setups only when one is at least as high in both."""
    if technique == "POM":
        reads = pom_texture_reads(params["steps"], params.get("refine", POM_REFINE))
    elif technique == "DISPLACEMENT":
        return 1, triangles * 4 ** params["subdivision"]
    else:
        reads = COST_READS[technique]
    return reads, triangles

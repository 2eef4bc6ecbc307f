"""A camera's view volume as planes in camera space, and polygons and segments clipped against it (numpy only).

Contract
--------
* Camera space is Blender's: the camera looks down -Z, +X is right, +Y up; positions are metres.
* `View` describes one camera at one frame: `ortho`, `focal_px` (perspective: pixels per unit of x / depth;
  orthographic: pixels per metre), the image `width` and `height` in pixels, the principal point offset
  `centre_px` (from the lens shift) and `clip_start` / `clip_end` in metres.
* `project(view, points)` maps (..., 3) camera-space points to (..., 2) pixels, origin at the image centre.
* `clip_polygons(view, polygons)` clips (T, 3, 3) triangles and returns (P, M, 3) vertices with a (P,) count
  and the (P,) index of the triangle each piece came from; only pieces with three or more vertices remain.
  A triangle whose corners are all off-screen but which crosses the image (one quad as a floor) yields a
  piece, so it counts as visible.
* `clip_segments(view, a, b)` clips (S, 3) segments and returns the clipped ends and a (S,) inside mask.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class View:
    ortho: bool
    focal_px: float
    width: int
    height: int
    centre_px: tuple = (0.0, 0.0)
    clip_start: float = 0.1
    clip_end: float = 1000.0


def planes(view):
    """(6, 4) planes (a, b, c, e): a point is inside where a x + b y + c z + e >= 0 for all of them."""
    f = view.focal_px
    cx, cy = view.centre_px
    half_w, half_h = view.width / 2.0, view.height / 2.0
    near = (0.0, 0.0, -1.0, -view.clip_start)  # depth = -z
    far = (0.0, 0.0, 1.0, view.clip_end)
    if view.ortho:
        # Orthographic: pixel = f * x + c, linear in x alone.
        sides = [(f, 0.0, 0.0, cx + half_w), (-f, 0.0, 0.0, half_w - cx),
                 (0.0, f, 0.0, cy + half_h), (0.0, -f, 0.0, half_h - cy)]
    else:
        # Perspective: pixel = f * x / d + c with d = -z; multiplied through by d > 0.
        sides = [(f, 0.0, -(cx + half_w), 0.0), (-f, 0.0, -(half_w - cx), 0.0),
                 (0.0, f, -(cy + half_h), 0.0), (0.0, -f, -(half_h - cy), 0.0)]
    return np.array([near, far, *sides], dtype=np.float64)


def project(view, points):
    points = np.asarray(points, dtype=np.float64)
    xy = points[..., :2]
    if not view.ortho:
        xy = xy / np.maximum(-points[..., 2:3], 1e-12)
    return xy * view.focal_px + np.asarray(view.centre_px, dtype=np.float64)


def _distances(plane, points):
    return points @ plane[:3] + plane[3]


def clip_polygons(view, triangles):
    """Sutherland-Hodgman against every plane, all triangles at once; see the module docstring."""
    triangles = np.asarray(triangles, dtype=np.float64)
    count_planes = 6
    capacity = 3 + count_planes  # each plane adds at most one vertex
    polys = np.zeros((len(triangles), capacity, 3))
    polys[:, :3] = triangles
    counts = np.full(len(triangles), 3, dtype=np.int64)
    source = np.arange(len(triangles))
    rows = np.arange(len(triangles))
    for plane in planes(view):
        dist = _distances(plane, polys)
        out = np.zeros_like(polys)
        written = np.zeros(len(polys), dtype=np.int64)
        for i in range(capacity - 1):
            valid = i < counts
            j = np.where(i + 1 < counts, i + 1, 0)
            current, following = polys[:, i], polys[rows, j]
            d0, d1 = dist[:, i], dist[rows, j]
            keep = valid & (d0 >= 0.0)
            out[rows[keep], written[keep]] = current[keep]
            written += keep
            crossing = valid & ((d0 >= 0.0) != (d1 >= 0.0))
            t = d0[crossing] / (d0[crossing] - d1[crossing])
            out[rows[crossing], written[crossing]] = current[crossing] + t[:, None] * (
                following[crossing] - current[crossing])
            written += crossing
        alive = written >= 3
        polys, counts, source = out[alive], written[alive], source[alive]
        rows = np.arange(len(polys))
    return polys, counts, source


def screen_area(view, polys, counts):
    """(P,) area in square pixels of clipped pieces (shoelace over the projected vertices)."""
    if not len(polys):
        return np.zeros(0)
    pixels = project(view, polys)
    index = np.arange(polys.shape[1])
    following = np.where(index[None, :] + 1 < counts[:, None], index[None, :] + 1, 0)
    nxt = np.take_along_axis(pixels, following[..., None], axis=1)
    cross = pixels[..., 0] * nxt[..., 1] - pixels[..., 1] * nxt[..., 0]
    cross = np.where(index[None, :] < counts[:, None], cross, 0.0)
    return 0.5 * np.abs(cross.sum(axis=1))


def clip_segments(view, a, b):
    """Liang-Barsky against every plane: (a', b', inside) for (S, 3) segment ends."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t0 = np.zeros(len(a))
    t1 = np.ones(len(a))
    inside = np.ones(len(a), dtype=bool)
    for plane in planes(view):
        d0, d1 = _distances(plane, a), _distances(plane, b)
        inside &= (d0 >= 0.0) | (d1 >= 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d0 != d1, d0 / (d0 - d1), 0.0)
        t0 = np.where(d0 < 0.0, np.maximum(t0, t), t0)
        t1 = np.where(d1 < 0.0, np.minimum(t1, t), t1)
    inside &= t0 <= t1
    return a + t0[:, None] * (b - a), a + t1[:, None] * (b - a), inside

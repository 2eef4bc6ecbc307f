"""Tangent frames of a mesh per texel, and normal maps converted between tangent and object space (numpy only).

Contract
--------
``rasterize_uv(positions, corner_verts, face_offsets, corner_uvs, shape, corner_tris=None) -> UVRaster``

- ``positions`` (V, 3), ``corner_verts`` (L,), ``face_offsets`` (F + 1,), ``corner_uvs`` (L, 2): the arrays
  ``bake.tangents.mikktspace`` takes, with the same meaning (object space, face ``f`` owns the corners
  ``face_offsets[f]:face_offsets[f + 1]``).
- ``corner_tris`` (T, 3): the renderer's triangles of EVERY face as corner indices (Blender's
  ``loop_triangles``). ``None``: every face is fan-triangulated from its first corner, which is Blender's split
  of every convex quad (and wrong only for concave faces).
- ``shape`` = ``(rows, cols)`` of the image. Row 0 is the top (v = 1), column 0 the left (u = 0), as
  OpenImageIO and the rest of ``bake/`` store images. Texel ``(r, c)`` is sampled at its centre
  ``u = (c + 0.5) / cols``, ``v = 1 - (r + 0.5) / rows``, where Blender's bake samples (up to its offset of
  0.001 texel). UVs are not wrapped: only the unit square is rasterized, as Blender's bake does.
- A texel belongs to the triangle whose UV triangle contains its centre, edges included (within 1e-6 texel).
  Where several do (a centre on a shared edge, overlapping islands) the LAST triangle in order wins, as
  Blender's bake rasterizer writes them. Triangles of zero UV area cover nothing.

``UVRaster`` holds ``shape``; ``triangles`` (T, 3) int64 corner indices; ``triangle`` (H, W) int64, the
covering triangle or -1 outside every island; ``weights`` (H, W, 3) float32, the barycentric weights of that
triangle's corners at the texel centre (they sum to 1; 0 outside); ``dp_du`` and ``dp_dv`` (T, 3) float64,
each triangle's dP/du and dP/dv in object units per UV unit (zero for zero UV area). ``inside`` is
``triangle >= 0``; ``interpolate(corner_values)`` interpolates any (L,) or (L, C) corner attribute to
(H, W) or (H, W, C) float32, 0 outside.

``texel_frames(raster, corner_normals, tangents, signs, unit_normal=False) -> TexelFrames``

- ``corner_normals`` (L, 3): shading normal per corner (flat faces carry the face normal in every corner);
  ``tangents`` (L, 3) and ``signs`` (L,): ``mikktspace``'s output, ``render_tangents``' or another basis.
- Per texel, as Cycles' Normal Map node does (``svm_node_normal_map``): ``tangent`` (H, W, 3) is the
  barycentric interpolation of the corner tangents, NOT normalised; ``normal`` (H, W, 3) that of the corner
  normals, not normalised either (MikkTSpace's own pixel recipe; Blender's tangent-space bake, and the Normal
  Map node of Cycles 4.5 and 5.0), or normalised with ``unit_normal=True`` (the Normal Map node of Cycles 5.3,
  measured: 0.003 degrees against 0.10 unnormalised on a UV sphere). ``sign`` (H, W) is the interpolated sign
  (exactly +-1 wherever a triangle's corners agree, i.e. on every non-degenerate triangle). ``bitangent()`` is
  ``sign * cross(normal, tangent)``: for sign +1, (tangent, bitangent, normal) is right-handed. All float32,
  0 outside.

``render_tangents(positions, corner_verts, corner_normals, corner_uvs, corner_tris)``: ``mikktspace`` run on
the renderer's triangles as separate faces, scattered back to the corners: (L, 3) tangents, (L,) signs. Cycles
computes the tangents its Normal Map node decodes with this way, on its triangles, while ``calc_tangents`` and
Blender's tangent-space bake use the mesh's quads (measured on Suzanne at 128²: 0.96 degrees mean between the
two decodes of one map). A corner two triangles share takes the value of the later one (they agree unless
their UV orientations differ); corners no triangle uses keep MikkTSpace's fallback.

``tangent_to_object(normals, frames, padding=0, fill=(0, 0, 1), convention="OPENGL")``

- ``normals`` (H, W, 3): tangent-space vectors as decoded from colour (``2 * colour - 1``), x along +u, y along
  +v (``"OPENGL"``, green up; ``"DIRECTX"`` negates y), z along the normal. Any length: like the Normal Map
  node, the decode does not normalise them first.
- Inside every island: ``normalize(x * tangent + y * bitangent + z * normal)`` with the unnormalised frame,
  which is the Normal Map node at strength 1. Where that is zero, the normalised shading normal.
- Result (H, W, 3) float32 unit object-space normals.

``object_to_tangent(normals, frames, padding=0, fill=(0, 0, 1), convention="OPENGL")``

- ``normals`` (H, W, 3): object-space vectors, any length.
- Inside: ``normalize(M^-1 n)`` with ``M = [tangent bitangent normal]`` (columns), which is Blender's
  tangent-space bake (``RE_bake_normal_world_to_tangent``) and the exact inverse of ``tangent_to_object``:
  decoding the result gives ``normalize(n)`` back, to float32 rounding. A singular frame gives (0, 0, 1).
- Result (H, W, 3) float32 unit tangent-space vectors (encode as colour with ``(c + 1) / 2``).

Both conversions: texels outside every island are ``fill`` (a unit vector, default (0, 0, 1)), except the
``padding`` texels nearest an island, which ``pad_islands`` fills from it. Non-finite input, wrong shapes or
a negative padding raise ``SpaceError``.

``pad_islands(normals, inside, padding)``: ``padding`` rounds of dilation; in each, every texel not yet filled
that has filled 4-neighbours takes their normalised mean, else one with filled diagonal neighbours takes
theirs. So a texel ``d <= padding`` steps (8-connected) from an island holds a value from its nearest island
texels, and the rest is unchanged. Dilation stops at the image border (no wrap, as UVs are not wrapped).

Memory: a raster holds 20 bytes per texel, frames another 28: about 0.8 GB at 4096². Conversions work in chunks
of 2^18 texels beside their (H, W, 3) float32 input and output.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import BumpLabError
from .normals import CONVENTIONS
from .tangents import mikktspace

__all__ = ("SpaceError", "UVRaster", "TexelFrames", "rasterize_uv", "texel_frames", "render_tangents",
           "tangent_to_object", "object_to_tangent", "pad_islands")

# Texel centres this close to an edge (in texels) count as on it: no gap opens between two triangles that
# share an edge when rounding puts the centre a hair outside both.
_EDGE_TOLERANCE = 1e-6
# Triangles are rasterized in batches of about this many candidate texels (bounding-box estimate).
_BATCH_TEXELS = 1 << 22
# Barycentric weights are computed in chunks of this many texels (float64 scratch that stays in cache).
_WEIGHT_CHUNK = 1 << 18
# Conversions run over chunks of this many texels.
_CONVERT_CHUNK = 1 << 18


class SpaceError(BumpLabError, ValueError):
    """Input the tangent/object-space conversion cannot use: shapes, non-finite values, options."""


# --------------------------------------------------------------------------------------------------
# Validation


def _array(name, value, ndim, width=None, dtype=np.float64):
    arr = np.asarray(value)
    if arr.ndim != ndim or (width is not None and arr.shape[-1] != width):
        want = f"(..., {width})" if width is not None else f"{ndim} dimensions"
        raise SpaceError(f"{name} must have shape {want}, got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.number) and not np.iscomplexobj(arr)):
        raise SpaceError(f"{name} must be real numbers, got dtype {arr.dtype}")
    if dtype is not None and np.issubdtype(dtype, np.floating) and not np.isfinite(arr).all():
        raise SpaceError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(arr, dtype=dtype)


def _shape(shape):
    try:
        rows, cols = (int(v) for v in shape)
    except (TypeError, ValueError):
        raise SpaceError(f"shape must be (rows, cols), got {shape!r}") from None
    if rows < 1 or cols < 1:
        raise SpaceError(f"shape must be positive, got {shape!r}")
    return rows, cols


def _triangles(face_offsets, n_corners, corner_tris):
    if corner_tris is not None:
        tris = _array("corner_tris", corner_tris, 2, 3, dtype=np.int64)
        if len(tris) and (tris.min() < 0 or tris.max() >= n_corners):
            raise SpaceError(f"corner_tris must index the {n_corners} corners")
        return tris
    offsets = _array("face_offsets", face_offsets, 1, dtype=np.int64)
    if len(offsets) == 0 or offsets[0] != 0 or offsets[-1] != n_corners:
        raise SpaceError(f"face_offsets must start at 0 and end at the corner count {n_corners}")
    sizes = np.diff(offsets)
    if (sizes < 3).any():
        raise SpaceError(f"face {int(np.flatnonzero(sizes < 3)[0])} has fewer than 3 corners")
    # Fan from each face's first corner: (0 1 2), (0 2 3), ...
    counts = sizes - 2
    first = np.repeat(offsets[:-1], counts)
    step = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.stack([first, first + step + 1, first + step + 2], axis=1)


# --------------------------------------------------------------------------------------------------
# Stage: rasterize


@dataclass(frozen=True)
class UVRaster:
    """Which triangle covers each texel centre and where; see the module docstring."""

    shape: tuple
    triangles: np.ndarray
    triangle: np.ndarray
    weights: np.ndarray
    dp_du: np.ndarray
    dp_dv: np.ndarray

    @property
    def inside(self):
        return self.triangle >= 0

    def interpolate(self, corner_values):
        """(L,) or (L, C) per-corner values to (H, W) or (H, W, C) float32 at the texel centres, 0 outside."""
        values = np.asarray(corner_values, dtype=np.float32)
        scalar = values.ndim == 1
        values = values.reshape(len(values), -1)
        rows, cols = self.shape
        out = np.zeros((rows * cols, values.shape[1]), np.float32)
        texels = np.flatnonzero(self.triangle.ravel() >= 0)
        weights = self.weights.reshape(-1, 3)
        columns = [np.ascontiguousarray(values[:, k]) for k in range(values.shape[1])]
        for chunk in np.array_split(texels, max(1, len(texels) // _WEIGHT_CHUNK)):
            corners = np.take(self.triangles, self.triangle.ravel()[chunk], axis=0)
            w = weights[chunk]
            # One 1-D take per channel and corner: gathering whole rows of a 2-D array is several times slower.
            for k, column in enumerate(columns):
                out[chunk, k] = (w[:, 0] * column.take(corners[:, 0]) + w[:, 1] * column.take(corners[:, 1])
                                 + w[:, 2] * column.take(corners[:, 2]))
        return out.reshape(rows, cols) if scalar else out.reshape(rows, cols, -1)


def _uv_jacobians(p, uv):
    """Per triangle dP/du and dP/dv (T, 3): solve [p1 - p0, p2 - p0] = [dP/du dP/dv] [uv1 - uv0, uv2 - uv0]."""
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=det != 0)[:, None]
    dp_du = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    dp_dv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    return dp_du, dp_dv


def _spans(x, y, tri, rows, cols):
    """Scanline spans: for every (triangle, texel row) pair of the given triangles, the covered columns.

    x, y: (T, 3) corner coordinates in texels (x right, y down). Returns (tri, row, first col, count) arrays.
    """
    r0 = np.maximum(0, np.ceil(y.min(axis=1) - 0.5 - _EDGE_TOLERANCE)).astype(np.int64)
    r1 = np.minimum(rows - 1, np.floor(y.max(axis=1) - 0.5 + _EDGE_TOLERANCE)).astype(np.int64)
    n_rows = np.maximum(0, r1 - r0 + 1)
    pair_tri = np.repeat(tri, n_rows)
    start = np.cumsum(n_rows) - n_rows
    row = np.repeat(r0, n_rows) + np.arange(int(n_rows.sum())) - np.repeat(start, n_rows)
    local = np.repeat(np.arange(len(tri)), n_rows)
    xs, ys = x[local], y[local]
    centre_y = row + 0.5
    area = (xs[:, 1] - xs[:, 0]) * (ys[:, 2] - ys[:, 0]) - (xs[:, 2] - xs[:, 0]) * (ys[:, 1] - ys[:, 0])
    orient = np.sign(area)
    lo = np.full(len(row), -np.inf)
    hi = np.full(len(row), np.inf)
    empty = np.zeros(len(row), bool)
    for i in range(3):
        j = (i + 1) % 3
        ex, ey = xs[:, j] - xs[:, i], ys[:, j] - ys[:, i]
        # Inside this edge where orient * (ex (cy - yi) - ey (cx - xi)) >= -tolerance * |edge|: a * cx + b >= 0.
        a = -orient * ey
        b = orient * (ex * (centre_y - ys[:, i]) + ey * xs[:, i]) + _EDGE_TOLERANCE * np.hypot(ex, ey)
        bound = np.divide(-b, a, out=np.zeros_like(b), where=a != 0)
        lo = np.where(a > 0, np.maximum(lo, bound), lo)
        hi = np.where(a < 0, np.minimum(hi, bound), hi)
        empty |= (a == 0) & (b < 0)
    c0 = np.maximum(0, np.ceil(np.maximum(lo, -1.0) - 0.5)).astype(np.int64)
    c1 = np.minimum(cols - 1, np.floor(np.minimum(hi, cols + 1.0) - 0.5)).astype(np.int64)
    count = np.where(empty, 0, np.maximum(0, c1 - c0 + 1))
    return pair_tri, row, c0, count


def _last_occurrences(indices):
    """Positions of the last occurrence of each distinct value: numpy leaves the winner of repeated indices in
    one assignment undefined, so "later wins" writes only these."""
    _, first_reversed = np.unique(indices[::-1], return_index=True)
    return len(indices) - 1 - first_reversed


def _cover(triangle_map, x, y, tri, rows, cols):
    """Write the given triangles' index into the texels they cover; later triangles overwrite earlier."""
    pair_tri, row, c0, count = _spans(x, y, tri, rows, cols)
    total = int(count.sum())
    if total == 0:
        return
    start = np.cumsum(count) - count
    col = np.repeat(c0, count) + np.arange(total) - np.repeat(start, count)
    flat = np.repeat(row, count) * cols + col
    owner = np.repeat(pair_tri, count)
    keep = _last_occurrences(flat)
    triangle_map[flat[keep]] = owner[keep]


def _weights(x, y, triangle_map, rows, cols):
    """Barycentric weights (H * W, 3) float32 of each covered texel centre in its triangle."""
    # w0 and w1 are affine in the texel centre: w = a * cx + b * cy + c per triangle, precomputed once.
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    inv = np.divide(1.0, area, out=np.zeros_like(area), where=area != 0)
    coefficients = []
    for i, j in ((1, 2), (2, 0)):
        # Twice the signed area of (centre, p_i, p_j) over twice the triangle's.
        a = (y[:, i] - y[:, j]) * inv
        b = (x[:, j] - x[:, i]) * inv
        c = (x[:, i] * y[:, j] - x[:, j] * y[:, i]) * inv
        coefficients.append((a, b, c))
    weights = np.zeros((rows * cols, 3), np.float32)
    texels = np.flatnonzero(triangle_map >= 0)
    for chunk in np.array_split(texels, max(1, len(texels) // _WEIGHT_CHUNK)):
        t = triangle_map[chunk]
        cx = (chunk % cols) + 0.5
        cy = (chunk // cols) + 0.5
        w = np.empty((len(chunk), 3))
        for k, (a, b, c) in enumerate(coefficients):
            w[:, k] = a[t] * cx + b[t] * cy + c[t]
        w[:, 2] = 1.0 - w[:, 0] - w[:, 1]
        # Centres within the edge tolerance may fall a hair outside: clamp and renormalise.
        np.clip(w, 0.0, 1.0, out=w)
        w /= w.sum(axis=1, keepdims=True)
        weights[chunk] = w
    return weights


def rasterize_uv(positions, corner_verts, face_offsets, corner_uvs, shape, corner_tris=None):
    """The triangle and barycentric weights at every texel centre; see the module docstring."""
    rows, cols = _shape(shape)
    positions = _array("positions", positions, 2, 3)
    corner_verts = _array("corner_verts", corner_verts, 1, dtype=np.int64)
    corner_uvs = _array("corner_uvs", corner_uvs, 2, 2)
    n_corners = len(corner_verts)
    if len(corner_uvs) != n_corners:
        raise SpaceError(f"corner arrays disagree: {n_corners} corner_verts, {len(corner_uvs)} corner_uvs")
    if n_corners and (corner_verts.min() < 0 or corner_verts.max() >= len(positions)):
        raise SpaceError(f"corner_verts must index the {len(positions)} positions")
    triangles = _triangles(face_offsets, n_corners, corner_tris)

    uv = corner_uvs[triangles]
    dp_du, dp_dv = _uv_jacobians(positions[corner_verts[triangles]], uv)
    x = uv[..., 0] * cols
    y = (1.0 - uv[..., 1]) * rows
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    usable = np.flatnonzero(area != 0)

    triangle_map = np.full(rows * cols, -1, np.int64)
    # Batches in triangle order keep "the last triangle wins" across batches too.
    estimate = ((np.ptp(x[usable], axis=1) + 2) * (np.ptp(y[usable], axis=1) + 2)).astype(np.int64)
    batch = (np.cumsum(estimate) - estimate) // _BATCH_TEXELS
    for part in np.split(usable, np.flatnonzero(np.diff(batch)) + 1):
        if len(part):
            _cover(triangle_map, x[part], y[part], part, rows, cols)
    weights = _weights(x, y, triangle_map, rows, cols)
    return UVRaster((rows, cols), triangles, triangle_map.reshape(rows, cols), weights.reshape(rows, cols, 3),
                    dp_du, dp_dv)


# --------------------------------------------------------------------------------------------------
# Stage: frames


@dataclass(frozen=True)
class TexelFrames:
    """The interpolated tangent frame at every texel; see the module docstring."""

    raster: UVRaster
    tangent: np.ndarray
    normal: np.ndarray
    sign: np.ndarray

    @property
    def inside(self):
        return self.raster.inside

    def bitangent(self):
        return (self.sign[..., None] * np.cross(self.normal, self.tangent)).astype(np.float32)


def texel_frames(raster, corner_normals, tangents, signs, unit_normal=False):
    """Corner normals, tangents and signs interpolated to the raster's texels; see the module docstring."""
    n_corners = int(raster.triangles.max(initial=-1)) + 1
    normals = _array("corner_normals", corner_normals, 2, 3)
    tangents = _array("tangents", tangents, 2, 3)
    signs = _array("signs", signs, 1)
    for name, arr in (("corner_normals", normals), ("tangents", tangents), ("signs", signs)):
        if len(arr) < n_corners:
            raise SpaceError(f"{name} has {len(arr)} rows, the raster's triangles index {n_corners} corners")
    normal = raster.interpolate(normals)
    if unit_normal:
        length = np.linalg.norm(normal, axis=2, keepdims=True)
        normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    return TexelFrames(raster, raster.interpolate(tangents), normal, raster.interpolate(signs))


def render_tangents(positions, corner_verts, corner_normals, corner_uvs, corner_tris):
    """MikkTSpace on the renderer's triangles, per corner; see the module docstring."""
    tris = _array("corner_tris", corner_tris, 2, 3, dtype=np.int64)
    corner_verts = _array("corner_verts", corner_verts, 1, dtype=np.int64)
    n_corners = len(corner_verts)
    if len(tris) and (tris.min() < 0 or tris.max() >= n_corners):
        raise SpaceError(f"corner_tris must index the {n_corners} corners")
    corners = tris.ravel()
    normals = np.asarray(corner_normals)
    uvs = np.asarray(corner_uvs)
    tangents = np.zeros((n_corners, 3), np.float32)
    tangents[:, 0] = 1
    signs = np.full(n_corners, -1, np.float32)
    if len(corners):
        tri_tangents, tri_signs = mikktspace(positions, corner_verts[corners], np.arange(0, len(corners) + 1, 3),
                                             normals[corners], uvs[corners])
        keep = _last_occurrences(corners)  # later triangles win
        tangents[corners[keep]] = tri_tangents[keep]
        signs[corners[keep]] = tri_signs[keep]
    return tangents, signs


# --------------------------------------------------------------------------------------------------
# Stage: convert


def _convention(convention):
    convention = str(convention).upper()
    if convention not in CONVENTIONS:
        raise SpaceError(f"convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    return convention


def _fill(fill):
    value = _array("fill", fill, 1, dtype=np.float64)
    length = np.linalg.norm(value) if value.shape == (3,) else 0.0
    if length == 0:
        raise SpaceError(f"fill must be a non-zero 3-vector, got {fill!r}")
    return (value / length).astype(np.float32)


def _normalized(v, fallback):
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(length > 0, v / np.where(length > 0, length, 1.0), fallback)


def _convert(normals, frames, padding, fill, convention, kernel):
    convention = _convention(convention)
    rows, cols = frames.raster.shape
    normals = _array("normals", normals, 3, 3, dtype=np.float32)
    if normals.shape != (rows, cols, 3):
        raise SpaceError(f"normals must have the frames' shape {(rows, cols, 3)}, got {normals.shape}")
    padding = int(padding)
    if padding < 0:
        raise SpaceError(f"padding must be >= 0, got {padding}")
    fill = _fill(fill)
    inside = frames.inside
    out = np.empty((rows * cols, 3), np.float32)
    out[...] = fill
    green = 1.0 if convention == "OPENGL" else -1.0
    texels = np.flatnonzero(inside.ravel())
    # In chunks: the float64 temporaries of a whole 4096² map would take gigabytes.
    for chunk in np.array_split(texels, max(1, len(texels) // _CONVERT_CHUNK)):
        tangent = frames.tangent.reshape(-1, 3)[chunk].astype(np.float64)
        normal = frames.normal.reshape(-1, 3)[chunk].astype(np.float64)
        bitangent = frames.sign.reshape(-1)[chunk].astype(np.float64)[:, None] * np.cross(normal, tangent)
        out[chunk] = kernel(normals.reshape(-1, 3)[chunk], tangent, bitangent, normal, green)
    return pad_islands(out.reshape(rows, cols, 3), inside, padding)


def _decode(c, tangent, bitangent, normal, green):
    combined = c[:, 0:1] * tangent + (green * c[:, 1:2]) * bitangent + c[:, 2:3] * normal
    # The Normal Map node falls back to the shading normal where the combination vanishes.
    return _normalized(combined, _normalized(normal, np.array([0.0, 0.0, 1.0])))


def _encode(n, tangent, bitangent, normal, green):
    # M^-1 n with M = [T B N] as columns: rows of the inverse are (B x N, N x T, T x B) / det(M).
    det = np.einsum("ij,ij->i", tangent, np.cross(bitangent, normal))
    scale = np.linalg.norm(tangent, axis=1) * np.linalg.norm(bitangent, axis=1) * np.linalg.norm(normal, axis=1)
    regular = np.abs(det) > 1e-12 * scale
    inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=regular)
    c = np.stack([np.einsum("ij,ij->i", np.cross(bitangent, normal), n),
                  np.einsum("ij,ij->i", np.cross(normal, tangent), n),
                  np.einsum("ij,ij->i", np.cross(tangent, bitangent), n)], axis=1) * inv_det[:, None]
    c[:, 1] *= green
    c[~regular] = (0.0, 0.0, 1.0)
    return _normalized(c, np.array([0.0, 0.0, 1.0]))


def tangent_to_object(normals, frames, padding=0, fill=(0.0, 0.0, 1.0), convention="OPENGL"):
    """Tangent-space normal map to object space with the texel frames; see the module docstring."""
    return _convert(normals, frames, padding, fill, convention, _decode)


def object_to_tangent(normals, frames, padding=0, fill=(0.0, 0.0, 1.0), convention="OPENGL"):
    """Object-space normal map to tangent space with the texel frames; see the module docstring."""
    return _convert(normals, frames, padding, fill, convention, _encode)


# --------------------------------------------------------------------------------------------------
# Stage: pad


_EDGE_NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))
_CORNER_NEIGHBOURS = ((-1, -1), (-1, 1), (1, -1), (1, 1))


def _any_neighbour(filled, offsets):
    """Per texel: does any neighbour at the given (row, col) offsets lie in the image and in `filled`?"""
    rows, cols = filled.shape
    found = np.zeros_like(filled)
    for dr, dc in offsets:
        # Destination texels [r, c] look at [r + dr, c + dc].
        dst = (slice(max(0, -dr), rows - max(0, dr)), slice(max(0, -dc), cols - max(0, dc)))
        src = (slice(max(0, dr), rows + min(0, dr)), slice(max(0, dc), cols + min(0, dc)))
        found[dst] |= filled[src]
    return found


def _neighbour_sums(values, filled, r, c, offsets):
    """For the texels (r, c): the sum of their filled neighbours' values at the offsets."""
    rows, cols = filled.shape
    total = np.zeros((len(r), values.shape[2]), np.float64)
    for dr, dc in offsets:
        nr, nc = r + dr, c + dc
        ok = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        ok[ok] = filled[nr[ok], nc[ok]]
        total[ok] += values[nr[ok], nc[ok]]
    return total


def pad_islands(normals, inside, padding):
    """Dilate unit vectors `padding` texels out of `inside`; see the module docstring. Returns a new array."""
    values = np.array(normals, dtype=np.float32)
    filled = np.asarray(inside, dtype=bool).copy()
    if values.ndim != 3 or values.shape[:2] != filled.shape:
        raise SpaceError(f"normals (H, W, C) and inside (H, W) disagree: {values.shape} and {filled.shape}")
    for _ in range(int(padding)):
        # Only the ring around what is filled can change: find it with boolean shifts, then work on its texels.
        edge_any = _any_neighbour(filled, _EDGE_NEIGHBOURS)
        ring = ~filled & (edge_any | _any_neighbour(filled, _CORNER_NEIGHBOURS))
        if not ring.any():
            break
        r, c = np.nonzero(ring)
        by_edge = edge_any[r, c]
        total = np.empty((len(r), values.shape[2]), np.float64)
        total[by_edge] = _neighbour_sums(values, filled, r[by_edge], c[by_edge], _EDGE_NEIGHBOURS)
        total[~by_edge] = _neighbour_sums(values, filled, r[~by_edge], c[~by_edge], _CORNER_NEIGHBOURS)
        values[r, c] = _normalized(total, values[r, c].astype(np.float64))
        filled[r, c] = True
    return values

"""MikkTSpace tangents over numpy arrays, matching Blender's ``Mesh.calc_tangents()``.

Contract
--------
``mikktspace(positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris=None)``

Inputs (any array-likes, converted once; integer arrays to int32, as Blender stores them: indices beyond 32 bits
are an error):

- ``positions``: (V, 3) float32 vertex positions, object space. Finite.
- ``corner_verts``: (L,) integer vertex index of every face corner, each in ``[0, V)``.
- ``face_offsets``: (F + 1,) integer, ``face_offsets[0] == 0``, ``face_offsets[-1] == L``; face ``f`` owns the
  corners ``face_offsets[f]:face_offsets[f + 1]``, at least 3 of them, in winding order.
- ``corner_normals``: (L, 3) float32 shading normal of every corner (Blender's ``Mesh.corner_normals``). Finite.
- ``corner_uvs``: (L, 2) float32 UV of every corner. Finite. ``None`` means "no UV map" and is an error.
- ``corner_tris``: (T, 3) integer corner indices of the renderer's tessellation (Blender's ``loop_triangles``),
  used only for faces of more than 4 corners. Rows of tris and quads are ignored. ``None``: such faces are
  fan-triangulated from their first corner (only right for convex faces).

Outputs:

- ``tangents``: (L, 3) float32, object space. Unit length wherever MikkTSpace assigns a tangent space. Where it
  assigns none (a corner only touched by triangles without usable UVs, or by degenerate triangles that share no
  welded vertex with a usable one) it is MikkTSpace's fallback ``(1, 0, 0)``; where the angle-weighted sum of a
  group cancels (tangent parallel to every normal), MikkTSpace's zero vector. Never NaN.
- ``signs``: (L,) float32, ``+1`` where the UV mapping preserves orientation, ``-1`` where it mirrors (and for
  the fallback). The bitangent is ``sign * cross(normal, tangent)``.

Invariants pinned by tests:

- Faces of 3 and 4 corners give, per corner, Blender's MikkTSpace result (the C++ port in
  ``intern/mikktspace/mikktspace.hh``): within float rounding of its parallel accumulation order.
- A face of more than 4 corners gives the result MikkTSpace gives for a mesh in which that face is replaced by
  its ``corner_tris`` as separate triangles (quads kept). Where those triangles disagree at a corner (only with
  a UV orientation flip inside the face) the first triangle that has a tangent space for it wins.
- Results do not depend on face order, except where MikkTSpace itself depends on it: the orientation a triangle
  with zero UV area adopts when groups of both orientations can reach it (the group seeded first in triangle
  order wins, also when it reaches the triangle through other such triangles), the pairing of non-manifold
  edges, and the welding of corners that differ only in the sign of a zero.

Stages (each a function below): validate -> build triangles (quad split rule, n-gon tessellation) -> weld
corners (bit-identical position, normal and UV; on meshes of up to 10000 faces also rows equal as floats that
Blender's hash set welds) -> mark degenerate triangles -> per-triangle tangent and orientation (with the quad
orientation fix) -> pair edges between welded vertices -> corner links -> orientation groups per welded vertex
(zero-UV-area triangles in seed order where groups of both orientations meet); on tri/quad meshes whose
triangles are all good, edge pairing and groups over face corners instead, which give the same groups ->
angle-weighted accumulation -> per-group averaging -> per-corner tangent spaces -> degenerate-triangle fix-up.
On big meshes, where a core is idle, the edge/group chain runs on a second thread beside the float chain (numpy
releases the GIL); otherwise the groups come first, so both chains' arrays are never held at once. Results are
identical either way.

Floating point follows the reference where it can change results: float32 throughout, the same operation
order, ``fast_acosf`` from Blender's port, ``> FLT_MIN`` as "not zero", and, for groups whose contributions
nearly cancel (poles) and for the two groups a quad's diagonal corner averages when their tangents nearly
cancel, the reference's float32 summation order.
"""

import os
import threading

import numpy as np

from ..errors import BumpLabError

__all__ = ("TangentError", "mikktspace", "fast_acos")

_F32 = np.float32
_FLT_MIN = _F32(np.finfo(np.float32).tiny)
_UNSET = -1
_INDEX = np.int32
_INDEX_MAX = np.iinfo(_INDEX).max


class TangentError(BumpLabError, ValueError):
    """Input that MikkTSpace cannot use: bad shapes, non-finite values, no UV map."""


# --------------------------------------------------------------------------------------------------
# Validation


def _as_array(name, value, dtype, ndim, width=None):
    if value is None:
        raise TangentError(f"{name} is missing")
    arr = np.asarray(value)
    if arr.ndim != ndim or (width is not None and arr.shape[1] != width):
        want = f"(N, {width})" if width is not None else "(N,)"
        raise TangentError(f"{name} must have shape {want}, got {arr.shape}")
    if dtype is _F32:
        if not np.issubdtype(arr.dtype, np.floating) and not np.issubdtype(arr.dtype, np.integer):
            raise TangentError(f"{name} must be numeric, got dtype {arr.dtype}")
        return np.ascontiguousarray(arr, dtype=_F32)
    if not np.issubdtype(arr.dtype, np.integer):
        raise TangentError(f"{name} must be integers, got dtype {arr.dtype}")
    # Indices are int32, as in Blender's meshes: half the memory of int64, and numpy gathers with them without
    # converting (np.bincount and np.take do convert: those get intp arrays).
    if arr.dtype != _INDEX and arr.size and (arr.max() > _INDEX_MAX or arr.min() < -_INDEX_MAX):
        raise TangentError(f"{name} holds indices beyond 32 bits")
    return np.ascontiguousarray(arr, dtype=_INDEX)


def _require_finite(name, arr, what):
    if np.isfinite(arr.sum()) or np.isfinite(arr).all():
        # A finite sum is the fast check; an overflowing sum of finite values falls through to the exact one.
        return
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise TangentError(f"{name} contain NaN or infinite values ({int(bad.sum())} {what}, first {first})")


def _validate(positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris):
    if corner_uvs is None:
        raise TangentError("no UV map: tangents need UV coordinates")
    positions = _as_array("positions", positions, _F32, 2, 3)
    corner_verts = _as_array("corner_verts", corner_verts, _INDEX, 1)
    face_offsets = _as_array("face_offsets", face_offsets, _INDEX, 1)
    if 3 * len(corner_verts) > _INDEX_MAX:
        raise TangentError(f"{len(corner_verts)} corners: more than 32-bit triangle corner indices hold")
    corner_normals = _as_array("corner_normals", corner_normals, _F32, 2, 3)
    corner_uvs = _as_array("corner_uvs", corner_uvs, _F32, 2, 2)
    n_corners = len(corner_verts)
    if len(corner_normals) != n_corners or len(corner_uvs) != n_corners:
        raise TangentError(
            f"corner arrays disagree: {n_corners} corner_verts, {len(corner_normals)} corner_normals, "
            f"{len(corner_uvs)} corner_uvs"
        )
    if len(face_offsets) == 0 or face_offsets[0] != 0 or face_offsets[-1] != n_corners:
        raise TangentError(f"face_offsets must start at 0 and end at the corner count {n_corners}")
    sizes = np.diff(face_offsets)
    if (sizes < 3).any():
        raise TangentError(f"face {int(np.flatnonzero(sizes < 3)[0])} has fewer than 3 corners")
    if n_corners and (corner_verts.min() < 0 or corner_verts.max() >= len(positions)):
        raise TangentError(f"corner_verts must index the {len(positions)} positions")
    _require_finite("positions", positions, "vertices")
    _require_finite("UVs", corner_uvs, "corners")
    _require_finite("corner normals", corner_normals, "corners")
    if corner_tris is not None:
        corner_tris = _as_array("corner_tris", corner_tris, _INDEX, 2, 3)
        if len(corner_tris) and (corner_tris.min() < 0 or corner_tris.max() >= n_corners):
            raise TangentError(f"corner_tris must index the {n_corners} corners")
    return positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris


# --------------------------------------------------------------------------------------------------
# Float helpers. All float stages are float32 written out in the reference's operation order (explicit
# x*x + y*y + z*z, multiply by 1/len): numpy's pairwise sums or a division would round differently.


def fast_acos(x):
    """Blender's fast_acosf (from Cycles' math_fast.h), in float32; max error ~4.5e-5 rad."""
    x = np.asarray(x, dtype=_F32)
    f = np.abs(x)
    one = _F32(1)
    m = np.where(f < one, one - (one - f), one)
    poly = _F32(1.5707963267) + m * (_F32(-0.213300989) + m * (_F32(0.077980478) + m * _F32(-0.02164095)))
    a = np.sqrt(one - m) * poly
    return np.where(x < 0, _F32(3.1415926535897932) - a, a).astype(_F32, copy=False)


# --------------------------------------------------------------------------------------------------
# Stage: triangles


def _fan_tris(face_offsets, faces):
    """Fan tessellation of the given faces from their first corner, (T, 3) corner indices."""
    sizes = face_offsets[faces + 1] - face_offsets[faces]
    counts = sizes - 2
    first = np.repeat(face_offsets[faces], counts)
    sub = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.stack([first, first + sub + 1, first + sub + 2], axis=1)


def _quad_split_02(cuv, cpos, start):
    """MikkTSpace's order-independent quad split: the shorter UV diagonal, ties by the position diagonal.

    True where the split is along corners 0-2. cuv, cpos: per-corner component arrays.
    """
    if len(start) and int(start[-1]) - int(start[0]) == 4 * (len(start) - 1):
        # The quads' corners form one run (all-quad meshes, quads between triangle fans): strided slices
        # instead of gathers.
        first = int(start[0])
        c0, c1, c2, c3 = (slice(first + k, first + 4 * len(start), 4) for k in range(4))
    else:
        start = start.astype(np.intp)
        c0, c1, c2, c3 = start, start + 1, start + 2, start + 3

    def dist2(components, a, b):
        # The reference's UV z is 1 on both ends: its squared difference adds an exact zero, so it is left out.
        total = None
        for c in components:
            d = c[a] - c[b]
            total = d * d if total is None else total + d * d
        return total

    uv_02 = dist2(cuv, c2, c0)
    uv_13 = dist2(cuv, c3, c1)
    pos_02 = dist2(cpos, c2, c0)
    pos_13 = dist2(cpos, c3, c1)
    return np.where(uv_02 != uv_13, uv_02 < uv_13, ~(pos_13 < pos_02))


# The corners of each kind of triangle within its face: a triangle; the first and second triangle of a quad
# split along 0-2, (0 1 2) (0 2 3); of a quad split along 1-3, (0 1 3) (1 2 3).
_TRI_IN_FACE = np.array([[0, 1, 2], [0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3]], _INDEX)


def _build_triangles(face_offsets, corner_tris, cuv, cpos):
    """Triangles in MikkTSpace's order: face order, quads as two triangles, n-gons as their tessellation.

    Returns (tri_corner (T, 3) corner indices, tri_face (T,) source face, quad_first (T,) bool marking the first
    triangle of a quad, whose partner is the next triangle).
    """
    sizes = np.diff(face_offsets)
    n_faces = len(sizes)
    start = face_offsets[:-1]
    tris_per_face = sizes - 2
    tri_face = np.repeat(np.arange(n_faces, dtype=_INDEX), tris_per_face)
    first_tri = np.cumsum(tris_per_face, dtype=_INDEX) - tris_per_face
    within = np.arange(len(tri_face), dtype=_INDEX) - first_tri[tri_face]
    quad_faces = np.flatnonzero(sizes == 4)
    kind = np.zeros(n_faces, _INDEX)
    kind[quad_faces] = np.where(_quad_split_02(cuv, cpos, start[quad_faces]), 1, 3)
    kind = kind[tri_face]
    kind += within
    ngon_faces = np.flatnonzero(sizes > 4)
    if len(ngon_faces):
        ngon_rows = sizes[tri_face] > 4
        kind[ngon_rows] = 0  # written below
    tri_corner = np.take(_TRI_IN_FACE, kind, axis=0)  # np.take: fancy indexing of rows is several times slower
    tri_corner += start[tri_face][:, None]
    quad_first = (kind == 1) | (kind == 3)
    if len(ngon_faces):
        tri_corner[ngon_rows] = _ngon_tris(face_offsets, corner_tris, sizes, ngon_faces)
    return tri_corner, tri_face, quad_first


def _ngon_tris(face_offsets, corner_tris, sizes, ngon_faces):
    """The triangles of the n-gons in face order: their rows of corner_tris, or a fan without them."""
    if corner_tris is None:
        return _fan_tris(face_offsets, ngon_faces)
    n_faces = len(sizes)
    face_of_corner = np.repeat(np.arange(n_faces), sizes)
    tri_src_face = face_of_corner[corner_tris[:, 0]]
    keep = sizes[tri_src_face] > 4
    ngon_tri_face = tri_src_face[keep]
    got = np.bincount(ngon_tri_face, minlength=n_faces)[ngon_faces]
    if (got != sizes[ngon_faces] - 2).any():
        bad = int(ngon_faces[np.flatnonzero(got != sizes[ngon_faces] - 2)[0]])
        raise TangentError(f"corner_tris has the wrong number of triangles for face {bad}")
    return corner_tris[keep][np.argsort(ngon_tri_face, kind="stable")]


# --------------------------------------------------------------------------------------------------
# Stage: weld
#
# The reference welds corners with bit-identical position, normal and UV (it hashes their bits), then pairs
# edges between welded vertices. Here: a 64-bit hash of the bits, one sort on its truncation, and an exact check
# of every row against its representative; a collision falls back to a sort on the whole hash, then to an exact,
# slower unique. Only corners of positions whose corners differ in normal or UV need that (`_weld_ids`).
#
# Blender's port inserts the corners into a linearly probed hash set that compares rows as floats, so rows
# that differ only in the sign of a zero weld when one meets the other while probing. Single-threaded (up to
# 10000 faces) that is deterministic and `_probed_weld` replays it; above, its threads insert in no fixed order
# and bit-identical rows weld (probe runs that meet are then rare).


_HASH_MULTIPLIERS = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0xD6E8FEB86659FD93)


def _hash_rows(words):
    """64-bit hash per row of a (N, K) uint32 array, K even."""
    w = words.view(np.uint64)
    n = len(words)
    h = np.zeros(n, np.uint64)
    # Two scratch columns reused for every word: no fresh pages per step.
    col = np.empty(n, np.uint64)
    shifted = np.empty(n, np.uint64)
    with np.errstate(over="ignore"):
        for k in range(w.shape[1]):
            np.multiply(w[:, k], np.uint64(_HASH_MULTIPLIERS[k]), out=col)
            np.right_shift(col, np.uint64(31), out=shifted)
            col ^= shifted
            h ^= col
            h *= np.uint64(0xBF58476D1CE4E5B9)
    return h


def _runs(sorted_hashes):
    new_run = np.empty(len(sorted_hashes), bool)
    new_run[:1] = True
    np.not_equal(sorted_hashes[1:], sorted_hashes[:-1], out=new_run[1:])
    return new_run


def _ids_in_order(order, new_run):
    ids = np.empty(len(order), _INDEX)
    ids[order] = np.cumsum(new_run, dtype=_INDEX) - 1
    return ids


def _row_ids_by_truncated_hash(h):
    """(ids, order, new_run) from the hashes `h` sorted on their top 63 - index_bits bits: equal rows get
    equal ids, ids are 0..(distinct truncated hashes - 1); exact unless two distinct rows collide, which
    ``_hash_runs_exact`` checks."""
    n = len(h)
    index_bits = max(1, (n - 1).bit_length())
    # Hash and row index packed into one int64 and sorted (faster than an argsort).
    packed = (h >> np.uint64(index_bits + 1)).view(np.int64)
    packed <<= index_bits
    packed |= np.arange(n, dtype=np.int64)
    packed.sort()
    order = packed & ((1 << index_bits) - 1)
    packed >>= index_bits
    new_run = _runs(packed)
    return _ids_in_order(order, new_run), order, new_run


def _row_ids_by_full_hash(h):
    """As `_row_ids_by_truncated_hash` on all 64 bits, with an argsort."""
    order = np.argsort(h)
    new_run = _runs(h[order])
    return _ids_in_order(order, new_run), order, new_run


def _hash_runs_exact(words, order, new_run):
    """True when inside every run of equal hashes each row equals the one before it (no collision)."""
    w = words.view(np.uint64)
    same = ~new_run[1:]
    for k in range(w.shape[1]):
        column = w[:, k][order]
        same &= column[1:] == column[:-1]
    return np.array_equal(same, ~new_run[1:])


def _row_ids_exact(words):
    """Ids per row, equal exactly for bit-identical rows: the slow path after a hash collision."""
    rows = np.ascontiguousarray(words).view(np.dtype((np.void, 4 * words.shape[1]))).ravel()
    return np.unique(rows, return_inverse=True)[1].ravel().astype(_INDEX)


def _row_ids(words):
    """Ids per row, equal exactly for bit-identical rows of a (N, K) uint32 array (K even, 2..8)."""
    h = _hash_rows(words)
    # The truncated hash collides somewhere once rows number in the millions; the full one hardly ever.
    for by_hash in (_row_ids_by_truncated_hash, _row_ids_by_full_hash):
        ids, order, new_run = by_hash(h)
        if _hash_runs_exact(words, order, new_run):
            return ids
    return _row_ids_exact(words)


def _position_ids(positions):
    """Per vertex an id shared exactly by bit-identical positions (duplicate vertices weld)."""
    words = np.zeros((len(positions), 4), np.uint32)
    words[:, :3] = positions.view(np.uint32)
    return _row_ids(words)


# Blender runs MikkTSpace single-threaded up to this many faces (`isParallel` in mikktspace.hh).
_SEQUENTIAL_MAX_FACES = 10000
_NEGATIVE_ZERO = np.uint32(0x80000000)


def _probed_weld(tri_corner, positions, corner_verts, normals, uvs):
    """Weld ids as Blender's hash set gives them single-threaded, or None where they are the bit weld's.

    Rows enter in triangle order (all triangles, degenerate ones too); a bit-identical row always finds its
    twin's cell, so only the first row of each bit pattern probes: from its hash's anchor cell onwards to
    the first empty cell (a new vertex) or the first cell holding a row equal as floats (that vertex).
    """
    if not any((a.view(np.uint32) == _NEGATIVE_ZERO).any() for a in (positions, normals, uvs)):
        return None
    words = np.empty((len(uvs), 8), np.uint32)
    words[:, 0:3] = positions.view(np.uint32)[corner_verts]
    words[:, 3:6] = normals.view(np.uint32)
    words[:, 6:8] = uvs.view(np.uint32)
    # Adding +0 turns -0 into +0 and changes nothing else: rows equal as floats get equal words.
    as_floats = words.view(_F32) + _F32(0)
    float_ids = _row_ids(as_floats.view(np.uint32))
    bit_ids = _row_ids(words)
    n_bit = int(bit_ids.max()) + 1
    if n_bit == int(float_ids.max()) + 1:
        return None  # float classes are unions of bit classes: equally many means the same classes
    order = tri_corner.ravel()
    first = np.full(n_bit, len(order), np.int64)
    np.minimum.at(first, bit_ids[order], np.arange(len(order)))
    bit_order = np.argsort(first)
    rows = order[first[bit_order]]
    capacity = int(len(order) / 0.8) + 1
    mask = (1 << (capacity - 1).bit_length()) - 1
    h = _blender_vertex_hash(words[rows]).astype(np.int64)
    anchor = np.where((h & mask) < capacity, h & mask, h % capacity)
    cell_float = [-1] * capacity
    cell_vertex = [0] * capacity
    vertex = np.empty(n_bit, np.int64)
    for k, (idx, f) in enumerate(zip(anchor.tolist(), float_ids[rows].tolist())):
        while cell_float[idx] >= 0 and cell_float[idx] != f:
            idx = idx + 1 if idx + 1 < capacity else 0
        if cell_float[idx] < 0:
            cell_float[idx] = f
            cell_vertex[idx] = k
        vertex[bit_order[k]] = cell_vertex[idx]
    return vertex[bit_ids].astype(_INDEX)


def _blender_vertex_hash(words):
    """mikktspace.hh's hash of (position, normal, (u, v, 1)) per row of (N, 8) uint32 float bits."""
    def hash3(x, y, z):
        return (x * np.uint32(73856093)) ^ (y * np.uint32(19349663)) ^ (z * np.uint32(83492791))

    def rotl(x, k):
        return (x << np.uint32(k)) | (x >> np.uint32(32 - k))

    one = np.full(len(words), _F32(1)).view(np.uint32)
    kx = hash3(words[:, 0], words[:, 1], words[:, 2])
    ky = hash3(words[:, 3], words[:, 4], words[:, 5])
    kz = hash3(words[:, 6], words[:, 7], one)
    start = np.uint32(0xDEADBEEF + (2 << 2) + 13)
    a, b, c = start + kx, start + ky, start + kz
    c = (c ^ b) - rotl(b, 14)
    a = (a ^ c) - rotl(c, 11)
    b = (b ^ a) - rotl(a, 25)
    return (c ^ b) - rotl(b, 16)


def _corner_words(corner_pid, normals, uvs):
    """(L, 6) uint32 per corner: position id, normal bits, UV bits. Corners weld when their rows are equal."""
    words = np.empty((len(uvs), 6), np.uint32)
    words[:, 0] = corner_pid
    words[:, 1:4] = normals.view(np.uint32)
    words[:, 4:6] = uvs.view(np.uint32)
    return words


# --------------------------------------------------------------------------------------------------
# Stage: degenerate triangles


def _degenerate(corner_fid, tri_corner):
    """A triangle is degenerate when two of its positions compare equal (float ==, as the reference)."""
    f = corner_fid[tri_corner]
    return (f[:, 0] == f[:, 1]) | (f[:, 0] == f[:, 2]) | (f[:, 1] == f[:, 2])


def _good_triangles(tri_corner, tri_face, quad_first, degenerate):
    """The non-degenerate triangles, in order: (corners or None if there are none, face, quad_first),
    quad_first now only where both triangles of the quad are good."""
    if not degenerate.any():
        return tri_corner, tri_face, quad_first
    good = np.flatnonzero(~degenerate)
    if len(good) == 0:
        return None, tri_face[good], quad_first[good]
    g_quad_first = quad_first[good] & np.append(np.diff(good) == 1, False)
    return tri_corner[good], tri_face[good], g_quad_first


def _quad_one_degenerate(quad_first, degenerate):
    """Triangles of quads in which exactly one of the two triangles is degenerate."""
    mismatch = quad_first & (degenerate != np.roll(degenerate, -1))
    return mismatch | np.roll(mismatch, 1)


# --------------------------------------------------------------------------------------------------
# Stage: per-triangle tangent and orientation


def _triangle_frames(px, py, pz, tu, tv):
    """Per triangle from (3, T) corner positions and UVs.

    Returns (tangent (3, T) components, orient_preserving (T,), group_with_any (T,), tex_area2 (T,)).
    """
    t21x = tu[1] - tu[0]
    t21y = tv[1] - tv[0]
    t31x = tu[2] - tu[0]
    t31y = tv[2] - tv[0]
    signed_area2 = t21x * t31y - t21y * t31x
    orient = signed_area2 > 0
    area_ok = np.abs(signed_area2) > _FLT_MIN
    neg_t31x = -t31x
    v_os = []  # the reference's vOs: dP/ds unnormalized
    v_ot = []  # vOt: dP/dt unnormalized
    for p in (px, py, pz):
        d1 = p[1] - p[0]
        d2 = p[2] - p[0]
        v_os.append(t31y * d1 - t21y * d2)
        v_ot.append(neg_t31x * d1 + t21x * d2)
    len_os2 = v_os[0] * v_os[0] + v_os[1] * v_os[1] + v_os[2] * v_os[2]
    len_ot2 = v_ot[0] * v_ot[0] + v_ot[1] * v_ot[1] + v_ot[2] * v_ot[2]
    os_ok = area_ok & (len_os2 > _FLT_MIN)
    f_s = np.where(orient, _F32(1), _F32(-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(os_ok, f_s / np.sqrt(len_os2), _F32(0)).astype(_F32)
    tangent = np.stack([c * scale for c in v_os])
    group_with_any = ~(os_ok & (len_ot2 > _FLT_MIN))
    return tangent, orient, group_with_any, np.abs(signed_area2)


def _fix_quad_orientation(orient, group_with_any, tex_area2, quad_first):
    """Both triangles of a healthy quad take one orientation: the larger UV area's, or the first's."""
    a = np.flatnonzero(quad_first & (orient != np.roll(orient, -1)))
    if len(a) == 0:
        return orient
    b = a + 1
    first_wins = group_with_any[b] | (tex_area2[a] >= tex_area2[b])
    orient = orient.copy()
    orient[b[first_wins]] = orient[a[first_wins]]
    orient[a[~first_wins]] = orient[b[~first_wins]]
    return orient


# --------------------------------------------------------------------------------------------------
# Stage: edge pairing


# Bits of an int64 sort key shared by the edge key and the half-edge index (one more is the direction bit).
_PACKED_KEY_BITS = 62


def _pair_edges(tri_w):
    """Pair each half-edge with one opposite half-edge between the same welded vertices.

    Half-edge ``3t + i`` runs from ``tri_w[t, i]`` to ``tri_w[t, (i + 1) % 3]`` (welded vertex ids). Returns
    the pairs as two arrays (a, b) of half-edges. Edges with more than two half-edges (non-manifold) pair
    greedily in half-edge order, as the reference does.
    """
    v0 = tri_w.ravel()
    v1 = np.take(tri_w, [1, 2, 0], axis=1).ravel()
    if len(v0) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if (v0 == v1).any():
        # Direction bits only tell half-edges apart that join two distinct vertices (always so between the
        # distinct positions of a good triangle).
        return _pair_edges_by_argsort(v0, v1)
    a, b, opposite, long_runs = _runs_of_edges(v0, v1)
    a, b = a[opposite], b[opposite]
    if long_runs is None:
        return a, b
    extra_a, extra_b = _pair_long_runs(*long_runs, v0, v1)
    return np.concatenate([a, extra_a]).astype(np.int64), np.concatenate([b, extra_b]).astype(np.int64)


def _edge_keys(v0, v1):
    """(exact key per undirected edge, the number of distinct key values)."""
    top = int(max(v0.max(), v1.max())) + 1
    edge = np.minimum(v0, v1).astype(np.int64)
    edge *= top
    edge += np.maximum(v0, v1)
    return edge, top * top


def _runs_of_edges(v0, v1):
    """Half-edges h from v0[h] to v1[h] (v0 != v1) sorted by edge: (a, b, opposite, long_runs) with a, b the
    half-edges of the runs of exactly two (one edge: also checked exactly where keys were hashed),
    opposite True where they run opposite ways, long_runs (order, run_start, run_len) of the sorted runs when
    some hold three or more half-edges, else None.

    Edge key, direction bit and half-edge index are packed into one int64: one sort instead of an argsort, and
    two half-edges of one edge are opposite when their direction bits differ (no gathers). Where the exact edge
    key does not fit (millions of vertices) a hash of it sorts equal edges together; edges whose hashes
    collide only make longer runs, resolved exactly by `_pair_long_runs`.
    """
    n_he = len(v0)
    edge, n_keys = _edge_keys(v0, v1)
    index_bits = max(1, (n_he - 1).bit_length())
    key_bits = _PACKED_KEY_BITS - index_bits
    hashed = (n_keys - 1).bit_length() > key_bits
    key = _edge_hash(edge, key_bits) if hashed else edge
    key <<= 1
    key |= v0 < v1
    key <<= index_bits
    key |= np.arange(n_he, dtype=np.int64)
    key.sort()
    ks = key >> (index_bits + 1)
    # same[i + 1]: sorted entries i and i + 1 are one edge. A run of exactly two is such a pair that neither
    # entry i - 1 nor entry i + 2 continues.
    same = np.zeros(n_he + 1, bool)
    np.equal(ks[1:], ks[:-1], out=same[1:n_he])
    del ks
    longer = same[:-2] | same[2:]
    two = np.flatnonzero(same[1:n_he] & ~longer)
    mask = (1 << index_bits) - 1
    ka, kb = key[two], key[two + 1]
    opposite = ((ka ^ kb) >> index_bits) & 1 != 0
    ka &= mask
    kb &= mask
    ka, kb = ka.astype(_INDEX), kb.astype(_INDEX)
    if hashed:
        # Sorted on hashes: check that both half-edges join the same two vertices.
        a0, a1, b0, b1 = v0[ka], v1[ka], v0[kb], v1[kb]
        exact = ((a0 == b0) & (a1 == b1)) | ((a0 == b1) & (a1 == b0))
        ka, kb, opposite = ka[exact], kb[exact], opposite[exact]
    if not (same[1:n_he] & longer).any():
        return ka, kb, opposite, None
    run_start = np.flatnonzero(~same[:n_he])
    run_len = np.diff(np.append(run_start, n_he))
    return ka, kb, opposite, (key & mask, run_start, run_len)


def _pair_long_runs(order, run_start, run_len, v0, v1):
    """The reference's greedy pairing in half-edge order within the sorted runs of three or more half-edges
    (rare: non-manifold edges, hash collisions): each half-edge pairs with the first later unpaired one that
    runs the other way between the same two vertices."""
    extra_a, extra_b = [], []
    paired = set()
    for s, length in zip(run_start[run_len > 2].tolist(), run_len[run_len > 2].tolist()):
        members = np.sort(order[s:s + length])
        starts, ends = v0[members].tolist(), v1[members].tolist()
        members = members.tolist()
        for j, ha in enumerate(members):
            if ha in paired:
                continue
            for k in range(j + 1, len(members)):
                hb = members[k]
                if hb not in paired and starts[j] == ends[k] and ends[j] == starts[k]:
                    paired.update((ha, hb))
                    extra_a.append(ha)
                    extra_b.append(hb)
                    break
    return extra_a, extra_b


def _pair_edges_by_argsort(v0, v1):
    """_pair_edges with an argsort on the exact edge keys (for half-edges that start and end at one vertex)."""
    edge = _edge_keys(v0, v1)[0]
    n_he = len(edge)
    order = np.argsort(edge, kind="stable")
    ks = edge[order]
    same = np.zeros(n_he + 1, bool)
    np.equal(ks[1:], ks[:-1], out=same[1:n_he])
    longer = same[:-2] | same[2:]
    two = np.flatnonzero(same[1:n_he] & ~longer)
    a, b = order[two], order[two + 1]
    opposite = v0[a] == v1[b]
    a, b = a[opposite], b[opposite]
    run_start = np.flatnonzero(~same[:n_he])
    run_len = np.diff(np.append(run_start, n_he))
    extra_a, extra_b = _pair_long_runs(order, run_start, run_len, v0, v1)
    return np.concatenate([a, extra_a]).astype(np.int64), np.concatenate([b, extra_b]).astype(np.int64)


def _edge_hash(edge, bits):
    """A non-negative int64 hash of the int64 edge keys, in `bits` bits."""
    h = edge.view(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    h ^= h >> np.uint64(29)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h >>= np.uint64(64 - bits)
    return h.view(np.int64)


def _weld_ids(corner_pid, n_positions, normals, uvs):
    """Per corner an id shared exactly by the corners that weld (bit-identical position, normal and UV).

    Where all corners of a position have the same normal and UV bits (most positions) that is the position id;
    the corners of the other positions get ids from n_positions on, one per distinct row.
    """
    rep = np.empty(n_positions, np.intp)  # intp: it indexes four gathers
    rep[corner_pid] = np.arange(len(corner_pid))  # any one corner of each position
    rep = rep[corner_pid]
    uv_bits = uvs.view(np.uint64).ravel()
    differs = uv_bits != uv_bits[rep]
    normal_bits = normals.view(np.uint32)
    for k in range(3):
        column = normal_bits[:, k]
        differs |= column != column[rep]
    if not differs.any():
        return corner_pid
    split = np.zeros(n_positions, bool)
    split[corner_pid[differs]] = True
    corners = np.flatnonzero(split[corner_pid])
    weld = corner_pid.copy()
    weld[corners] = n_positions + _row_ids(_corner_words(corner_pid[corners], normals[corners], uvs[corners]))
    return weld


_NEXT_STEP = np.array([1, 1, -2])


def _next_half_edge(h):
    """The next half-edge of the same triangle (3t + i -> 3t + (i + 1) % 3); a table is cheaper than np.where."""
    return h + _NEXT_STEP[h % 3]


def _corner_links(a, b, n):
    """For corner ``3t + i``, the corners of the same welded vertex across its two edges (or -1), from the
    paired half-edges (a[k], b[k]).

    ``link_out`` crosses edge i (leaving the corner), ``link_in`` crosses edge i-1 (arriving at it).
    """
    a_next = _next_half_edge(a)
    b_next = _next_half_edge(b)
    link_out = np.full(n, _UNSET, np.int64)
    link_in = np.full(n, _UNSET, np.int64)
    # Half-edge (a0 -> a1) paired with (a1 -> a0): the corner at a0 meets the far half-edge's end, and the
    # corner at a1 meets the far half-edge's start; and the same from the far side.
    link_out[a] = b_next
    link_in[a_next] = b
    link_out[b] = a_next
    link_in[b_next] = a
    return link_out, link_in


# --------------------------------------------------------------------------------------------------
# Stage: orientation groups


def _components(na, nb, node=None):
    """Connected components over corners with at most two neighbours each (na, nb; a corner's own index
    where it has none; every link seen from both ends: na[i] == j exactly when nb[j] == i, i != j);
    label = the component's smallest corner index. node: np.arange(len(na)) if the caller has it."""
    n = len(na)
    label = np.minimum(na, nb)
    np.minimum(label, np.arange(n, dtype=na.dtype) if node is None else node, out=label)
    across_a = label[na]
    across_b = label[nb]
    while True:
        # Labels always name a corner of the same component, never above a corner's own index; once they
        # agree across every link each component holds one label: its smallest corner. (A round on settled
        # labels changes none, so the first round needs no check.)
        np.minimum(across_a, across_b, out=across_a)
        np.minimum(across_a, label, out=across_a)
        # Pointer jumping: follow labels twice, which roughly doubles the reach of every round.
        label = across_a[across_a]
        label = label[label]
        across_a = label[na]
        across_b = label[nb]
        unsettled = across_a != label
        unsettled |= across_b != label
        count = np.count_nonzero(unsettled)
        if count == 0:
            return label
        if count * _FEW_UNSETTLED < n:
            if _settle(label, na, nb, np.flatnonzero(unsettled)):
                return label
            across_a = label[na]
            across_b = label[nb]


# After a round or two only a few corners (long fans) still disagree with a neighbour: rounds over those
# alone are much cheaper than whole-mesh rounds. Both reach the same labels (the smallest corner).
_FEW_UNSETTLED = 64
_SETTLE_ROUNDS = 32


def _settle(label, na, nb, nodes):
    """_components' rounds in place on the unsettled nodes only; True once every node is settled.

    A label changes only on these nodes, so only they and their neighbours (the links run both ways) can
    become unsettled. False after _SETTLE_ROUNDS rounds: whole-mesh rounds continue from the (still valid)
    labels.
    """
    for _ in range(_SETTLE_ROUNDS):
        lowest = np.minimum(label[na[nodes]], label[nb[nodes]])
        np.minimum(lowest, label[nodes], out=lowest)
        lowest = label[lowest]
        label[nodes] = label[lowest]
        nodes = np.unique(np.concatenate([nodes, na[nodes], nb[nodes]]))
        own = label[nodes]
        nodes = nodes[(label[na[nodes]] != own) | (label[nb[nodes]] != own)]
        if len(nodes) == 0:
            return True
    return False


def _link_components(link_out, link_in, active_out, active_in):
    node = np.arange(len(link_out))
    return _components(np.where(active_out, link_out, node), np.where(active_in, link_in, node))


def _active_links(link_out, link_in, oriented, orient):
    """Links usable by a group: both triangles have an orientation and it is the same."""
    if oriented.all() and (orient.all() or not orient.any()):
        # One orientation everywhere (no mirrored UVs): every link counts.
        return link_out >= 0, link_in >= 0
    kc = np.repeat(oriented, 3)
    oc = np.repeat(orient, 3)
    active = []
    for link in (link_out, link_in):
        ok = link >= 0
        tgt = np.where(ok, link, 0)
        ok &= kc & kc[tgt] & (oc[tgt] == oc)
        active.append(ok)
    return active


def _orient_group_with_any(link_out, link_in, orient, group_with_any):
    """Orientation for triangles without usable UVs (group-with-any): that of the first group reaching them.

    The reference floods one group at a time, in the order of their seed corners (the smallest corner of a
    triangle with usable UVs not yet in a group), around the seed's welded vertex, through triangles of the
    group's orientation and through group-with-any triangles none of whose corners is in a group yet, which
    adopt it. Which group comes first decides only where groups of both orientations can reach the same such
    triangle: elsewhere every reachable one takes the one orientation that reaches it (`_reachable_by`), and
    only the clusters around such conflicts are flooded in the reference's order (`_orient_in_seed_order`).
    Returns (orient, oriented): oriented is False for triangles no group reaches.
    """
    plus = _reachable_by(link_out, link_in, orient, group_with_any, True)
    minus = _reachable_by(link_out, link_in, orient, group_with_any, False)
    orient = np.where(group_with_any, plus, orient)
    oriented = ~group_with_any | plus | minus
    conflict = plus & minus
    if conflict.any():
        corners = _conflict_cluster_corners(link_out, link_in, group_with_any, conflict)
        _orient_in_seed_order(corners, link_out, link_in, orient, oriented, group_with_any)
    return orient, oriented


def _reachable_by(link_out, link_in, orient, group_with_any, orientation):
    """Per triangle: a group-with-any triangle that a group of the given orientation could reach if every
    group-with-any triangle let it pass (True also where others get there first)."""
    passable = np.repeat(group_with_any | (orient == orientation), 3)
    active = [(link >= 0) & passable & passable[link] for link in (link_out, link_in)]
    label = _link_components(link_out, link_in, *active)
    seeded = np.zeros(len(label), bool)
    seeded[label[np.repeat(~group_with_any & (orient == orientation), 3)]] = True
    return seeded[label].reshape(-1, 3).any(axis=1) & group_with_any


def _conflict_cluster_corners(link_out, link_in, group_with_any, conflict):
    """The corners (sorted) of every fan in a cluster holding a conflict triangle.

    A fan is a set of corners of one welded vertex joined by links (whatever the orientations); a cluster is
    a set of fans joined by group-with-any triangles (one corner in each of three fans). Groups live in one
    fan, and fans interact only through the group-with-any triangles they share, so clusters are independent.
    """
    node = np.arange(len(link_out))
    fan = _link_components(np.where(link_out >= 0, link_out, node), np.where(link_in >= 0, link_in, node),
                           link_out >= 0, link_in >= 0)
    gwa_fans = fan.reshape(-1, 3)[group_with_any]
    cluster = _union_labels(len(fan), np.concatenate([gwa_fans[:, 0], gwa_fans[:, 1]]),
                            np.concatenate([gwa_fans[:, 1], gwa_fans[:, 2]]))
    chosen = np.zeros(len(fan), bool)
    chosen[cluster[fan.reshape(-1, 3)[conflict].ravel()]] = True
    return np.flatnonzero(chosen[cluster[fan]])


def _union_labels(n, u, v):
    """Per node 0..n-1 the smallest node connected to it through the edges (u[k], v[k])."""
    label = np.arange(n)
    while True:
        lu, lv = label[u], label[v]
        if np.array_equal(lu, lv):
            return label
        # Hook the larger root of every edge under the smaller, then compress paths to roots.
        low = np.minimum(lu, lv)
        np.minimum.at(label, lu, low)
        np.minimum.at(label, lv, low)
        while True:
            up = label[label]
            if np.array_equal(up, label):
                break
            label = up


def _orient_in_seed_order(corners, link_out, link_in, orient, oriented, group_with_any):
    """The reference's group flooding, in seed order, over the given corners (whole fans, closed under the
    group-with-any triangles' corners); sets orient and oriented of their group-with-any triangles in place.

    Within one group the flood order is moot: a group stays around one welded vertex, where a triangle has
    one corner, so what it reaches depends only on the triangles' state before it started.
    """
    local = {c: k for k, c in enumerate(corners.tolist())}
    nbrs = [(local.get(a, -1), local.get(b, -1)) for a, b in zip(link_out[corners].tolist(),
                                                                  link_in[corners].tolist())]
    tri = (corners // 3).tolist()
    gwa = group_with_any[corners // 3].tolist()
    tri_orient = {t: bool(orient[t]) for t in set(tri)}
    claimed = set()  # group-with-any triangles with a corner in a group: their orientation is fixed
    in_group = [False] * len(corners)
    for seed in range(len(corners)):
        if gwa[seed] or in_group[seed]:
            continue
        own = tri_orient[tri[seed]]
        in_group[seed] = True
        stack = [seed]
        while stack:
            for k in nbrs[stack.pop()]:
                if k < 0 or in_group[k]:
                    continue
                t = tri[k]
                if gwa[k] and t not in claimed:
                    tri_orient[t] = own
                if tri_orient[t] != own:
                    continue
                if gwa[k]:
                    claimed.add(t)
                in_group[k] = True
                stack.append(k)
    gwa_tris = np.unique(corners // 3)
    gwa_tris = gwa_tris[group_with_any[gwa_tris]]
    orient[gwa_tris] = [tri_orient[t] for t in gwa_tris.tolist()]
    oriented[gwa_tris] = [t in claimed for t in gwa_tris.tolist()]


def _orientation_groups(pair_a, pair_b, orient, group_with_any):
    """Group label per triangle corner, whether it is in a group, and the final triangle orientations.

    pair_a, pair_b: the paired half-edges. A group is a maximal set of corners around one welded vertex
    connected through paired edges between triangles of equal orientation, holding at least one corner of a
    triangle with usable UVs. Its label is its smallest corner index. Triangles without usable UVs join the
    first group that reaches them and adopt its orientation; every corner of a group has its orientation.
    """
    n = 3 * len(orient)
    if group_with_any.any():
        link_out, link_in = _corner_links(pair_a, pair_b, n)
        orient, oriented = _orient_group_with_any(link_out, link_in, orient, group_with_any)
        label = _link_components(link_out, link_in, *_active_links(link_out, link_in, oriented, orient))
        has_good = np.zeros(n, bool)
        has_good[label[~np.repeat(group_with_any, 3)]] = True
        return label, has_good[label] & np.repeat(oriented, 3), orient
    # Every triangle has its orientation: link the corners of each pair of equal orientation directly.
    if orient.all() or not orient.any():
        a, b = pair_a, pair_b
    else:
        same = orient[pair_a // 3] == orient[pair_b // 3]
        a, b = pair_a[same], pair_b[same]
    a_next = _next_half_edge(a)
    b_next = _next_half_edge(b)
    na = np.arange(n)
    nb = na.copy()
    # As in _corner_links: across edge (a0 -> a1) the corner at a0 meets b's end, the corner at a1 b's start.
    na[a] = b_next
    nb[a_next] = b
    na[b] = a_next
    nb[b_next] = a
    return _components(na, nb), np.ones(n, bool), orient


# --------------------------------------------------------------------------------------------------
# Stage: edge pairing and orientation groups over face corners (the common case)
#
# In a mesh of triangles and quads whose triangles are all good (distinct positions, usable UVs), the two
# triangles of a quad always share its diagonal corners in one group: the quad fix gives them one orientation
# and the diagonal pairs them. So the groups can be found over face corners instead of triangle corners (two
# thirds of the nodes for quads): face half-edges pair as the triangles' half-edges do, unless an edge has three
# or more half-edges (the greedy order would differ) or a diagonal is also another edge; then the triangle
# stages above run instead.


def _next_corners(face_offsets):
    """Per corner the next corner of its face (in winding order)."""
    nxt = np.arange(1, face_offsets[-1] + 1, dtype=_INDEX)
    nxt[face_offsets[1:] - 1] = face_offsets[:-1]
    return nxt


def _prev_corners(face_offsets):
    """Per corner the previous corner of its face."""
    prv = np.arange(-1, face_offsets[-1] - 1, dtype=_INDEX)
    prv[face_offsets[:-1]] = face_offsets[1:] - 1
    return prv


def _split_diagonals(tri_corner, quad_first):
    """The corners at the ends of each quad's split diagonal: (0, 2) for (0 1 2)(0 2 3), (1, 3) for
    (0 1 3)(1 2 3) (the first triangle's corners 0 or 1, and 2)."""
    first = np.flatnonzero(quad_first)
    split_02 = tri_corner[first + 1, 1] == tri_corner[first, 2]
    return np.where(split_02, tri_corner[first, 0], tri_corner[first, 1]), tri_corner[first, 2]


def _pair_face_edges(weld, nxt, diagonals):
    """The paired face half-edges (a, b), each by its start corner, or None where the face corners do not carry
    the triangles' pairing. The diagonals enter the sort once each, so that another edge on one shows."""
    n = len(weld)
    d0, d1 = diagonals
    v0 = np.concatenate([weld, weld[d0]])
    v1 = np.concatenate([weld[nxt], weld[d1]])
    if (v0 == v1).any():
        return None
    a, b, opposite, long_runs = _runs_of_edges(v0, v1)
    if long_runs is not None:
        # Runs of three or more: non-manifold edges (then the triangle stages decide), or edges whose hashes
        # collide (big meshes), which split into exact edges of at most two half-edges each.
        split = _split_long_runs(*long_runs, v0, v1)
        if split is None:
            return None
        a, b, opposite = (np.concatenate([x, y]) for x, y in zip((a, b, opposite), split))
    if (np.maximum(a, b) >= n).any():
        return None
    return a[opposite], b[opposite]


def _split_long_runs(order, run_start, run_len, v0, v1):
    """The sorted runs of three or more half-edges split into exact edges: (a, b, opposite) of the edges with
    two half-edges, or None if an edge has three or more."""
    found_a, found_b, found_opposite = [], [], []
    for s, length in zip(run_start[run_len > 2].tolist(), run_len[run_len > 2].tolist()):
        members = order[s:s + length].tolist()
        edges = {}
        for h, p, q in zip(members, v0[members].tolist(), v1[members].tolist()):
            edges.setdefault((min(p, q), max(p, q)), []).append((h, p))
        for halves in edges.values():
            if len(halves) > 2:
                return None
            if len(halves) == 2:
                (ha, pa), (hb, pb) = halves
                found_a.append(ha)
                found_b.append(hb)
                found_opposite.append(pa != pb)
    return (np.array(found_a, _INDEX), np.array(found_b, _INDEX), np.array(found_opposite, bool))


def _face_groups(pairs, nxt, prv, orient_corner):
    """Orientation groups over face corners: (group per corner 0..G-1, orientation per group)."""
    a, b = pairs
    if not (orient_corner.all() or not orient_corner.any()):
        same = orient_corner[a] == orient_corner[b]
        a, b = a[same], b[same]
    n = len(nxt)
    node = np.arange(n, dtype=_INDEX)
    # Half-edge c (c -> nxt[c]) paired with p: corner c meets p's end nxt[p], corner nxt[c] meets p.
    partner = np.full(n, _UNSET, _INDEX)
    partner[a] = b
    partner[b] = a
    na = np.where(partner >= 0, nxt[partner], node)
    before = partner[prv]
    nb = np.where(before >= 0, before, node)
    del partner, before
    label = _components(na, nb, node)
    is_root = label == node
    return (np.cumsum(is_root, dtype=_INDEX) - 1)[label], orient_corner[is_root]


# --------------------------------------------------------------------------------------------------
# Stage: accumulation and averaging


class _FloatScratch:
    """Buffers of shape (3 corners, B triangles) for the contributions, reused block after block: fresh
    temporaries would be new pages from the kernel (one projection alone made fourteen)."""

    def __init__(self, n_tris):
        def vec():
            return [np.empty((3, n_tris), _F32) for _ in range(3)]

        self.edge, self.a, self.b, self.w = vec(), vec(), vec(), vec()
        self.d, self.t, self.u, self.cos = (np.empty((3, n_tris), _F32) for _ in range(4))
        self.mask = np.empty((3, n_tris), bool)

    def view(self, n):
        """The same buffers for a block of n <= B triangles."""
        part = object.__new__(_FloatScratch)
        for name, value in vars(self).items():
            setattr(part, name, [v[:, :n] for v in value] if isinstance(value, list) else value[:, :n])
        return part


def _project3(n, v, w, sc):
    """mikk::project on component arrays into w: (v - n dot(n, v)) normalized, a zero result stays zero.

    n, w: three (3, B) arrays; v: three arrays broadcasting to them. Same operations, in the same order, as
    float3 arithmetic in mikktspace.hh.
    """
    d, t = sc.d, sc.t
    np.multiply(n[0], v[0], out=d)
    np.multiply(n[1], v[1], out=t)
    d += t
    np.multiply(n[2], v[2], out=t)
    d += t
    for k in range(3):
        np.multiply(n[k], d, out=t)
        np.subtract(v[k], t, out=w[k])
    length = d  # d is no longer needed
    np.multiply(w[0], w[0], out=length)
    np.multiply(w[1], w[1], out=t)
    length += t
    np.multiply(w[2], w[2], out=t)
    length += t
    np.sqrt(length, out=length)
    np.not_equal(length, 0, out=sc.mask)
    t.fill(1)
    np.divide(_F32(1), length, out=t, where=sc.mask)
    for k in range(3):
        w[k] *= t
    return w


def _fast_acos_into(x, out, sc):
    """fast_acos(x) into out (x in [-1, 1]), the same operations on scratch buffers."""
    f, m, t = sc.u, sc.d, sc.t
    np.abs(x, out=f)
    np.subtract(_F32(1), f, out=t)
    np.subtract(_F32(1), t, out=m)
    np.greater_equal(f, _F32(1), out=sc.mask)
    np.copyto(m, _F32(1), where=sc.mask)
    poly = f  # f is no longer needed
    np.multiply(m, _F32(-0.02164095), out=poly)
    poly += _F32(0.077980478)
    poly *= m
    poly += _F32(-0.213300989)
    poly *= m
    poly += _F32(1.5707963267)
    np.subtract(_F32(1), m, out=t)
    np.sqrt(t, out=t)
    t *= poly
    np.copyto(out, t)
    np.less(x, 0, out=sc.mask)
    np.subtract(_F32(3.1415926535897932), t, out=out, where=sc.mask)
    return out


def _corner_contributions(pos, nrm, tri_tangent, contributes, out, out_angle, sc):
    """Per triangle corner: the triangle tangent projected into the corner's tangent plane, times the corner
    angle measured in that plane (fast_acosf, as Blender's port), into out (three (3, B) arrays) and
    out_angle ((3, B)); zero where not ``contributes``. The projection is unit or zero, so |contribution| <=
    angle.

    pos, nrm: three (3, B) component arrays (corner i of triangle t at [i, t]); tri_tangent: (3, B).
    """
    nxt = [1, 2, 0]
    prv = [2, 0, 1]
    for k in range(3):
        np.subtract(pos[k][nxt], pos[k], out=sc.edge[k])
    a = _project3(nrm, sc.edge, sc.a, sc)
    for k in range(3):
        np.subtract(pos[k][prv], pos[k], out=sc.edge[k])
    b = _project3(nrm, sc.edge, sc.b, sc)
    cos = sc.cos
    np.multiply(a[0], b[0], out=cos)
    np.multiply(a[1], b[1], out=sc.t)
    cos += sc.t
    np.multiply(a[2], b[2], out=sc.t)
    cos += sc.t
    np.clip(cos, _F32(-1), _F32(1), out=cos)
    _fast_acos_into(cos, out_angle, sc)
    out_angle *= contributes
    contribution = _project3(nrm, [c[None, :] for c in tri_tangent], sc.w, sc)
    for k in range(3):
        np.multiply(contribution[k], out_angle, out=out[k])


# Triangles per block in the float stages: their temporaries (~64 KiB) stay in cache and on the heap; whole-mesh
# temporaries would be fresh pages from the kernel at every call.
_FLOAT_BLOCK = 16384


def _frame_stage(g_corner, cpos, cuv):
    """Triangle frames for all good triangles, block by block: (orient (before the quad fix), group_with_any,
    tex_area2) per triangle and the triangle tangents (3, T). Separate from the contributions so the
    orientation groups can start on them."""
    n_tris = len(g_corner)
    orient = np.empty(n_tris, bool)
    group_with_any = np.empty(n_tris, bool)
    tex_area2 = np.empty(n_tris, _F32)
    tangent = np.empty((3, n_tris), _F32)
    for t0 in range(0, n_tris, _FLOAT_BLOCK):
        t1 = min(t0 + _FLOAT_BLOCK, n_tris)
        # intp: each gather below with int32 indices would cast them again.
        corners_t = np.ascontiguousarray(g_corner[t0:t1].T, dtype=np.intp)
        tangent[:, t0:t1], orient[t0:t1], group_with_any[t0:t1], tex_area2[t0:t1] = _triangle_frames(
            *(c[corners_t] for c in cpos), *(c[corners_t] for c in cuv))
    return orient, group_with_any, tex_area2, tangent


def _contribution_stage(g_corner, cpos, cnrm, tangent, group_with_any):
    """(contribution, angle) for the whole mesh, block by block, corner-major: contribution[k][i * T + t] is
    component k at corner i of triangle t, angle[i * T + t] its angle."""
    n_tris = len(g_corner)
    contribution = [np.empty((3, n_tris), _F32) for _ in range(3)]
    angle = np.empty((3, n_tris), _F32)
    scratch = _FloatScratch(min(n_tris, _FLOAT_BLOCK))
    for t0 in range(0, n_tris, _FLOAT_BLOCK):
        t1 = min(t0 + _FLOAT_BLOCK, n_tris)
        # intp: each gather below with int32 indices would cast them again.
        corners_t = np.ascontiguousarray(g_corner[t0:t1].T, dtype=np.intp)
        sc = scratch if t1 - t0 == _FLOAT_BLOCK else scratch.view(t1 - t0)
        _corner_contributions([c[corners_t] for c in cpos], [c[corners_t] for c in cnrm], tangent[:, t0:t1],
                              ~group_with_any[t0:t1], [c[:, t0:t1] for c in contribution], angle[:, t0:t1], sc)
    return [c.reshape(-1) for c in contribution], angle.reshape(-1)


def _compact_groups(label, in_group, orient):
    """Number the groups 0..G-1: (group per triangle corner, -1 for none; orientation per group)."""
    n = len(label)
    is_root = label == np.arange(n)
    is_root &= in_group
    rank = np.cumsum(is_root) - 1
    group = rank[label]
    if not in_group.all():
        group[~in_group] = _UNSET
    return group, orient[np.flatnonzero(is_root) // 3]


# A group whose contributions nearly cancel (a pole) keeps mostly rounding noise: there the reference's exact
# float32 summation order decides the direction, so such groups are summed again in that order. The same holds
# for the two groups a quad's diagonal corner averages when their tangents nearly cancel.
_CANCELLATION = 0.05


def _corner_major_groups(group, n_groups):
    """Group per corner-major entry (as the contributions), n_groups for corners in no group."""
    group_cm = group.reshape(-1, 3).T.ravel()
    return np.where(group_cm >= 0, group_cm, n_groups)


def _group_tangents(contribution, angle, group_cm, n_groups, threaded=False):
    """(G, 3) float32: per group the normalized sum of its corners' contributions (a zero sum stays zero).

    contribution, angle, group_cm: corner-major (as _contribution_stage returns them); group_cm is n_groups
    for corners in no group. threaded: two of the four sums on a second thread.
    """
    def sums_of(values):
        # Corners in no group go to one extra bin that is dropped.
        return [np.bincount(group_cm, weights=v, minlength=n_groups + 1)[:n_groups] for v in values]

    job = _Job(lambda: sums_of(contribution[:2]), threaded)
    sums_z, magnitude = sums_of([contribution[2], angle])
    sums = job.result() + [sums_z]
    cancelling = np.sqrt(sums[0] * sums[0] + sums[1] * sums[1] + sums[2] * sums[2]) < _CANCELLATION * magnitude
    sums = np.stack(sums, axis=1).astype(_F32)
    if cancelling.any():
        sums[cancelling] = _sequential_sums(contribution, group_cm, cancelling, n_groups)[cancelling]
    return _normalize_rows(sums)


def _diagonal_groups_in_order(group_tangent, split_diagonals, contribution, group_cm):
    """group_tangent with the groups of nearly cancelling diagonal averages summed in the reference's order."""
    _, g1, g2 = split_diagonals
    if not len(g1):
        return group_tangent
    both = group_tangent[g1] + group_tangent[g2]
    near = np.sqrt((both * both).sum(axis=1)) < 2 * _CANCELLATION
    if not near.any():
        return group_tangent
    n_groups = len(group_tangent)
    chosen = np.zeros(n_groups, bool)
    chosen[g1[near]] = True
    chosen[g2[near]] = True
    sums = _sequential_sums(contribution, group_cm, chosen, n_groups)
    group_tangent = group_tangent.copy()
    group_tangent[chosen] = _normalize_rows(sums[chosen])
    return group_tangent


def _sequential_sums(contribution, group_cm, chosen, n_groups):
    """(G, 3) float32 sums in the reference's order for the chosen groups (zero for the others).

    The reference adds triangle by triangle, corner by corner; corner-major entry i * T + t is corner i of
    triangle t, so that order sorts by (t, i).
    """
    nodes = np.flatnonzero(chosen[np.minimum(group_cm, n_groups - 1)] & (group_cm < n_groups))
    n_tris = len(group_cm) // 3
    t, i = nodes % n_tris, nodes // n_tris
    nodes = nodes[np.lexsort((i, t, group_cm[nodes]))]
    g = group_cm[nodes]
    start = np.flatnonzero(np.append(True, g[1:] != g[:-1]))
    rank = np.arange(len(nodes)) - np.repeat(start, np.diff(np.append(start, len(nodes))))
    out = np.zeros((n_groups, 3), _F32)
    for k in range(int(rank.max(initial=-1)) + 1):
        sel = rank == k
        gk = g[sel]
        # One entry per group at each rank: no repeated indices in this update.
        for axis, c in enumerate(contribution):
            out[gk, axis] = out[gk, axis] + c[nodes[sel]]
    return out


def _normalize_rows(v):
    """float3::normalize per row of (N, 3) float32: multiply by 1/len; a zero row stays zero."""
    length = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
    inv = np.divide(_F32(1), length, out=np.ones_like(length), where=length != 0)
    return v * inv[:, None]


def _quad_diagonals(tri_corner, quad_first):
    """The triangle corners on quad diagonals, (first triangle's, second triangle's), from _build_triangles'
    split: (0 1 2)(0 2 3) shares first 0 = second 0 and first 2 = second 1; (0 1 3)(1 2 3) shares first 1 =
    second 0 and first 2 = second 2. Needs no groups, so it is ready before they are."""
    first_tri = np.flatnonzero(quad_first)
    second_tri = first_tri + 1
    split_02 = tri_corner[second_tri, 1] == tri_corner[first_tri, 2]
    shared_node = np.concatenate([second_tri * 3, second_tri * 3 + np.where(split_02, 1, 2)])
    first_node = np.concatenate([first_tri * 3 + np.where(split_02, 0, 1), first_tri * 3 + 2])
    return first_node, shared_node


def _corner_groups(n_corners, tri_corner, quad_first, ngon_tri, group, diagonals=None):
    """Per corner the group whose tangent space it takes (-1: none), and the quad diagonal corners whose two
    triangles are in different groups: (corner_group, (slots, first groups, second groups)).

    A quad corner on the split diagonal belongs to two triangles: the first triangle's group wins if it has
    one (the reference averages the two when they differ, see _corner_spaces). An n-gon corner takes the
    first of its triangles that has a group.
    """
    slot = tri_corner.ravel()
    first_node, shared_node = _quad_diagonals(tri_corner, quad_first) if diagonals is None else diagonals
    g_first, g_second = group[first_node], group[shared_node]

    # Give both triangle corners of a diagonal corner the winning group, so one scatter over all triangle
    # corners writes the same value twice and its order is moot.
    value = group.copy()
    winner = np.where(g_first >= 0, g_first, g_second)
    value[shared_node] = winner
    value[first_node] = winner
    corner_group = np.full(n_corners, _UNSET, np.int64)
    if ngon_tri.any():
        ngon_node = np.repeat(ngon_tri, 3)
        corner_group[slot[~ngon_node]] = value[~ngon_node]
        node = np.flatnonzero((group >= 0) & ngon_node)
        big = np.iinfo(np.int64).max
        first = np.full(n_corners, big, np.int64)
        np.minimum.at(first, slot[node], node)
        s = np.flatnonzero(first < big)
        corner_group[s] = group[first[s]]
    else:
        corner_group[slot] = value
    differ = (g_first >= 0) & (g_second >= 0) & (g_first != g_second)
    return corner_group, (slot[shared_node[differ]], g_first[differ], g_second[differ])


def _corner_spaces(corner_group, split_diagonals, group_tangent, group_orient):
    """Per corner (tangent (L, 3), orient (L,), assigned (L,)) from _corner_groups' result.

    Where the two triangles of a diagonal corner are in different groups the reference averages their
    tangents (unless equal) and keeps the later triangle's orientation.
    """
    n_corners = len(corner_group)
    assigned = corner_group >= 0
    if assigned.all():
        # np.take on rows is several times faster than fancy indexing of a 2-D array.
        tangent = np.take(group_tangent, corner_group, axis=0)
        orient = group_orient[corner_group]
    else:
        tangent = np.zeros((n_corners, 3), _F32)
        tangent[:, 0] = 1
        tangent[assigned] = group_tangent[corner_group[assigned]]
        orient = np.zeros(n_corners, bool)
        orient[assigned] = group_orient[corner_group[assigned]]
    s, g1, g2 = split_diagonals
    if len(s):
        t1, t2 = group_tangent[g1], group_tangent[g2]
        averaged = _normalize_rows(t1 + t2)
        same = (t1 == t2).all(axis=1)
        averaged[same] = t1[same]
        tangent[s] = averaged
        orient[s] = group_orient[g2]
    return tangent, orient, assigned


def _degenerate_fixup(tangent, orient, assigned, tri_corner, tri_face, quad_first, weld, degenerate,
                      face_offsets, corner_fid):
    """Give corners of degenerate triangles a tangent space from a good triangle.

    Degenerate triangles copy, per corner, the space of the first good triangle corner with the same welded
    vertex. The missing corner of a quad whose other triangle is degenerate copies the space of the good
    triangle's corner at the same position.
    """
    good = ~degenerate
    quad_one_degen = _quad_one_degenerate(quad_first, degenerate)
    good_nodes = (np.flatnonzero(good)[:, None] * 3 + np.arange(3)).ravel()
    slot_flat = tri_corner.ravel()
    w_flat = weld[slot_flat]
    big = np.iinfo(np.int64).max
    first_good = np.full(int(weld.max()) + 1, big, np.int64)
    np.minimum.at(first_good, w_flat[good_nodes], good_nodes)
    deg_nodes = (np.flatnonzero(degenerate & ~quad_one_degen)[:, None] * 3 + np.arange(3)).ravel()
    src = first_good[w_flat[deg_nodes]]
    ok = src < big
    dst_slot = slot_flat[deg_nodes[ok]]
    # An n-gon corner that a good triangle already covers keeps that space.
    keep = ~assigned[dst_slot]
    src_slot = slot_flat[src[ok]][keep]
    dst_slot = dst_slot[keep]
    tangent[dst_slot] = tangent[src_slot]
    orient[dst_slot] = orient[src_slot]

    fix = np.flatnonzero(good & quad_one_degen)
    if len(fix):
        start = face_offsets[tri_face[fix]]
        face_vertex = tri_corner[fix] - start[:, None]
        present = np.zeros((len(fix), 4), bool)
        present[np.arange(len(fix))[:, None], face_vertex] = True
        missing = np.where(~present[:, 1], 1, np.where(~present[:, 2], 2, np.where(~present[:, 3], 3, 0)))
        dst = start + missing
        same = corner_fid[tri_corner[fix]] == corner_fid[dst][:, None]
        pick = np.argmax(same, axis=1)
        found = same.any(axis=1)
        src = tri_corner[fix, pick][found]
        dst = dst[found]
        tangent[dst] = tangent[src]
        orient[dst] = orient[src]
    return tangent, orient


# --------------------------------------------------------------------------------------------------
# Entry point


def _float_position_ids(positions, pid):
    """Ids equal where positions compare equal as floats: the bit ids unless some coordinate is -0.0."""
    if not (np.signbit(positions) & (positions == 0)).any():
        return pid
    return _position_ids(positions + _F32(0))


def _fallback_spaces(n_corners):
    """MikkTSpace's fallback for every corner: tangent (1, 0, 0), sign -1."""
    tangents = np.zeros((n_corners, 3), _F32)
    tangents[:, 0] = 1
    return tangents, np.full(n_corners, -1, _F32)


def mikktspace(positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris=None):
    """MikkTSpace tangent and bitangent sign per corner; see the module docstring for the contract."""
    positions, corner_verts, face_offsets, normals, uvs, corner_tris = _validate(
        positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris
    )
    n_corners = len(corner_verts)
    if n_corners == 0:
        return _fallback_spaces(0)

    # Two chains: one computes the position ids, pairs edges and builds the orientation groups, the other builds
    # triangles, their frames and the corner contributions; side by side on a worker thread (numpy releases the
    # GIL) on big meshes where a core is idle, else the groups first.
    threaded = _second_thread(n_corners)
    triangles = _Slot()
    orientation = _Slot()

    def position_ids():
        pid = _position_ids(positions)
        fid = _float_position_ids(positions, pid)
        corner_pid = pid[corner_verts]
        return corner_pid, corner_pid if fid is pid else fid[corner_verts]

    def connectivity():
        """(("faces" or "triangles", groups) or None, weld ids per corner)."""
        corner_pid = ids_job.result()[0]
        weld = _weld_ids(corner_pid, len(positions), normals, uvs)
        g_corner, probed, diagonals = triangles.get()
        if probed is not None:
            weld = probed
        if g_corner is None:
            return None, weld
        # Pair before waiting for the orientations: pairing needs none.
        face_pairs = None
        if diagonals is not None:
            nxt = _next_corners(face_offsets)
            face_pairs = _pair_face_edges(weld, nxt, diagonals)
        orient, group_with_any, orient_corner = orientation.get()
        if face_pairs is not None and orient_corner is not None:
            return ("faces", _face_groups(face_pairs, nxt, _prev_corners(face_offsets), orient_corner)), weld
        label, in_group, orient = _orientation_groups(*_pair_edges(weld[g_corner]), orient, group_with_any)
        return ("triangles", _compact_groups(label, in_group, orient)), weld

    ids_job = _Job(position_ids, threaded)
    connectivity_job = _Job(connectivity, threaded)
    try:
        # Component arrays per corner (normals and UVs as strided columns: they are only gathered from).
        cpos = [positions[:, k][corner_verts] for k in range(3)]
        cnrm = [normals[:, k] for k in range(3)]
        cuv = [uvs[:, k] for k in range(2)]
        tri_corner, tri_face, quad_first = _build_triangles(face_offsets, corner_tris, cuv, cpos)
        probed = None
        if len(tri_corner) - int(quad_first.sum()) <= _SEQUENTIAL_MAX_FACES:
            probed = _probed_weld(tri_corner, positions, corner_verts, normals, uvs)
        corner_pid, corner_fid = ids_job.result()
        degenerate = _degenerate(corner_fid, tri_corner)
        any_degenerate = bool(degenerate.any())
        g_corner, g_face, g_quad_first = _good_triangles(tri_corner, tri_face, quad_first, degenerate)
        # Groups over face corners need tris and quads only, every triangle good (see the stage).
        on_faces = not any_degenerate and not (np.diff(face_offsets) > 4).any()
        triangles.put((g_corner, probed, _split_diagonals(tri_corner, quad_first) if on_faces else None))
        if g_corner is not None:
            orient, group_with_any, tex_area2, tri_tangent = _frame_stage(g_corner, cpos, cuv)
            orient = _fix_quad_orientation(orient, group_with_any, tex_area2, g_quad_first)
            orient_corner = None
            if on_faces and not group_with_any.any():
                face_first = np.flatnonzero(~np.append(False, quad_first[:-1]))
                orient_corner = np.repeat(orient[face_first], np.diff(face_offsets))
            orientation.put((orient, group_with_any, orient_corner))
            if not threaded:
                # One chain after the other: the groups first, so that their temporaries and the
                # contributions are never held at once.
                connectivity_job.result()
            contribution, angle = _contribution_stage(g_corner, cpos, cnrm, tri_tangent, group_with_any)
            del tri_tangent, cpos
    finally:
        # Never leave the worker waiting, also on an error here.
        triangles.fail()
        orientation.fail()
    if g_corner is None:
        connectivity_job.result()
        return _fallback_spaces(n_corners)

    (mode, groups), weld = connectivity_job.result()
    if mode == "faces":
        corner_group, group_orient = groups
        # Every triangle corner takes its face corner's group; sums in the reference's corner-major order
        # (intp: np.bincount would convert int32 at every call).
        group_cm = corner_group[g_corner.T].ravel().astype(np.intp)
        group_tangent = _group_tangents(contribution, angle, group_cm, len(group_orient), threaded)
        signs = np.where(group_orient[corner_group], _F32(1), _F32(-1))
        return np.take(group_tangent, corner_group, axis=0), signs

    group, group_orient = groups
    n_groups = len(group_orient)
    group_cm = _corner_major_groups(group, n_groups).astype(np.intp, copy=False)
    # The group sums on the worker, the corner-to-group map here.
    tangent_job = _Job(lambda: _group_tangents(contribution, angle, group_cm, n_groups), threaded)
    ngon_tri = np.diff(face_offsets)[g_face] > 4
    corner_group, split_diagonals = _corner_groups(n_corners, g_corner, g_quad_first, ngon_tri, group,
                                                   _quad_diagonals(g_corner, g_quad_first))
    group_tangent = _diagonal_groups_in_order(tangent_job.result(), split_diagonals, contribution, group_cm)
    tangent, orient_c, assigned = _corner_spaces(corner_group, split_diagonals, group_tangent, group_orient)
    if any_degenerate:
        tangent, orient_c = _degenerate_fixup(tangent, orient_c, assigned, tri_corner, tri_face, quad_first,
                                              weld, degenerate, face_offsets, corner_fid)
    signs = np.where(orient_c, _F32(1), _F32(-1))
    return tangent, signs


class _Slot:
    """A value handed from one thread to another once: get() blocks until put()."""

    def __init__(self):
        self._event = threading.Event()
        self._value = None
        self._failed = False

    def put(self, value):
        self._value = value
        self._event.set()

    def fail(self):
        """Release a waiting get() with an error, unless a value was already put."""
        if not self._event.is_set():
            self._failed = True
            self._event.set()

    def get(self):
        self._event.wait()
        if self._failed:
            raise RuntimeError("the thread producing this value failed")
        return self._value


# Below this many corners a thread costs more than it saves.
_THREAD_MIN_CORNERS = 50000


def _second_thread(n_corners):
    """Whether the two chains run side by side: on big meshes, where a core is idle. With the load average at or
    above the cores but one, a second thread only adds contention (measured at 2.1M corners under load: 27%
    more CPU time and slower than one thread), and one chain after the other also holds less memory."""
    if n_corners < _THREAD_MIN_CORNERS:
        return False
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average (Windows)
        return True
    return load < (os.cpu_count() or 1) - 1


class _Job:
    """Runs a function now on a thread (or, unthreaded, on the first result() call); result() re-raises."""

    def __init__(self, func, threaded):
        self._func = func
        self._result = self._error = self._thread = None
        self._done = False
        if threaded:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

    def _run(self):
        try:
            self._result = self._func()
        except BaseException as error:  # re-raised in the caller's thread
            self._error = error
        self._done = True

    def result(self):
        if self._thread is not None:
            self._thread.join()
        elif not self._done:
            self._run()
        if self._error is not None:
            raise self._error
        return self._result


# ==================================================================================================
# Lengyel's per-triangle tangents (the classic method): its own section, after MikkTSpace.
#
# Contract
# --------
# ``lengyel(positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris=None)`` takes the
# arguments of ``mikktspace`` (same shapes, dtypes, validation, ``TangentError``) and returns the same
# ``(tangents (L, 3) float32, signs (L,) float32)``, with the bitangent ``sign * cross(normal, tangent)``.
# Lengyel (2001, "Computing Tangent Space Basis Vectors for an Arbitrary Mesh"):
#
# 1. Triangles: faces of 3 and 4 corners fan from their first corner, (0 1 2) (0 2 3), which is how Blender
#    splits convex quads for rendering; faces of more corners take their ``corner_tris`` rows (else a fan).
# 2. Per triangle, with e1 = p1 - p0, e2 = p2 - p0, (s1, t1) = uv1 - uv0, (s2, t2) = uv2 - uv0 and
#    r = s1 t2 - s2 t1: T = (t2 e1 - t1 e2) / r = dP/du and B = (s1 e2 - s2 e1) / r = dP/dv. Triangles with
#    r == 0 (no UV area) add nothing.
# 3. A vertex is a set of corners with the same vertex index, corner normal and UV (bit-exact, -0 == +0):
#    the renderer's vertex once split at UV seams and sharp edges. Every triangle adds its T and B, unweighted
#    and unnormalised, to the vertices of its three corners (so a triangle counts with its |dP/du|).
# 4. Per corner, with n the unit corner normal: tangent = normalize(T - n (n . T)) (Gram-Schmidt), and
#    sign = -1 where (n x tangent) . B < 0, else +1.
# 5. Where T vanishes or is parallel to n (no usable triangle, or contributions that cancel, as at a vertex
#    shared by a mirrored and an unmirrored triangle with equal UVs): the unit vector perpendicular to n
#    nearest +x (+y if n is along x), sign +1. Never NaN.
#
# Unlike MikkTSpace there is no orientation grouping, no angle weighting and no normalisation before the sum:
# that is where the two disagree (seams shared by mirrored islands, poles, uneven triangle sizes).
# Computed in float64, returned as float32. Uses `_validate`, `_fan_tris`, `_corner_words` and `_row_ids` from the
# MikkTSpace stages above.

__all__ += ("lengyel",)


def _lengyel_triangles(face_offsets, corner_tris):
    sizes = np.diff(face_offsets)
    small = np.flatnonzero(sizes <= 4)
    tris = [_fan_tris(face_offsets, small)]
    ngons = np.flatnonzero(sizes > 4)
    if len(ngons):
        if corner_tris is None:
            tris.append(_fan_tris(face_offsets, ngons))
        else:
            face_of_corner = np.repeat(np.arange(len(sizes)), sizes)
            tris.append(corner_tris[sizes[face_of_corner[corner_tris[:, 0]]] > 4])
    return np.concatenate(tris)


def _lengyel_vertices(corner_verts, normals, uvs):
    """Vertex id per corner: equal for corners with the same vertex index, normal bits and UV bits."""
    # Adding +0.0 turns -0.0 into +0.0, so the two weld as the renderer compares them.
    return _row_ids(_corner_words(corner_verts, normals + _F32(0), uvs + _F32(0)))


def _lengyel_perpendicular(n):
    """Unit vectors perpendicular to the unit rows of n: +x (or +y where n is along x) minus its n part."""
    axis = np.zeros_like(n)
    along_x = np.abs(n[:, 0]) > 0.9
    axis[~along_x, 0] = 1.0
    axis[along_x, 1] = 1.0
    t = axis - n * np.einsum("ij,ij->i", n, axis)[:, None]
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def _lengyel_dot(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _lengyel_cross(a, b):
    # np.cross on (N, 3) rows is several times slower than the written-out components.
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def lengyel(positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris=None):
    """Lengyel's per-triangle tangents per corner; see the contract at the head of this section."""
    positions, corner_verts, face_offsets, normals, uvs, corner_tris = _validate(
        positions, corner_verts, face_offsets, corner_normals, corner_uvs, corner_tris
    )
    n_corners = len(corner_verts)
    if n_corners == 0:
        return np.zeros((0, 3), _F32), np.zeros(0, _F32)
    tris = _lengyel_triangles(face_offsets, corner_tris)
    pos = positions.astype(np.float64)
    uv = uvs.astype(np.float64)
    # np.take on rows: fancy indexing of a 2-D array gathers several times slower.
    p0, p1, p2 = (np.take(pos, corner_verts[tris[:, k]], axis=0) for k in range(3))
    uv0 = np.take(uv, tris[:, 0], axis=0)
    s1, t1 = (np.take(uv, tris[:, 1], axis=0) - uv0).T
    s2, t2 = (np.take(uv, tris[:, 2], axis=0) - uv0).T
    e1, e2 = p1 - p0, p2 - p0
    r = s1 * t2 - s2 * t1
    inv_r = np.divide(1.0, r, out=np.zeros_like(r), where=r != 0)
    sdir = (e1 * (t2 * inv_r)[:, None] - e2 * (t1 * inv_r)[:, None])
    tdir = (e2 * (s1 * inv_r)[:, None] - e1 * (s2 * inv_r)[:, None])

    vertex = _lengyel_vertices(corner_verts, normals, uvs)
    n_vertices = int(vertex.max()) + 1
    slot = vertex[tris]
    t_sum = np.zeros((n_vertices, 3))
    b_sum = np.zeros((n_vertices, 3))
    for k in range(3):
        for c in range(3):
            t_sum[:, k] += np.bincount(slot[:, c], sdir[:, k], n_vertices)
            b_sum[:, k] += np.bincount(slot[:, c], tdir[:, k], n_vertices)

    n = normals.astype(np.float64)
    n_length = np.sqrt(_lengyel_dot(n, n))
    n *= np.divide(1.0, n_length, out=np.zeros_like(n_length), where=n_length > 0)[:, None]
    t = np.take(t_sum, vertex, axis=0)
    t_length = np.sqrt(_lengyel_dot(t, t))
    t -= n * _lengyel_dot(n, t)[:, None]
    length = np.sqrt(_lengyel_dot(t, t))
    # A projection below 1e-9 of the sum (or of the unit scale) is rounding noise: no tangent direction.
    usable = length > 1e-9 * np.maximum(t_length, 1e-30)
    t *= np.divide(1.0, length, out=np.zeros_like(length), where=usable)[:, None]
    fallback = ~usable
    if fallback.any():
        n_fallback = n[fallback]
        n_fallback[_lengyel_dot(n_fallback, n_fallback) == 0] = (0.0, 0.0, 1.0)
        t[fallback] = _lengyel_perpendicular(n_fallback)
    signs = np.where(_lengyel_dot(_lengyel_cross(n, t), np.take(b_sum, vertex, axis=0)) < 0, _F32(-1), _F32(1))
    signs[fallback] = 1
    return t.astype(_F32), signs

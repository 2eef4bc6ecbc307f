"""The pure MikkTSpace core (`bake/tangents.py`): analytic cases and each clause of its contract. No bpy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bumplab.bake import tangents as core
from bumplab.bake.tangents import TangentError, fast_acos, mikktspace


def grid(n=4, size=1.0, height=None, uv=None):
    """An n x n quad grid in xy: (positions, corner_verts, face_offsets, corner_normals, corner_uvs).

    uv(x, y) -> (u, v) per corner (default u = x, v = y); height(x, y) bends it (normals from the analytic
    surface z = height, so they are smooth and shared)."""
    xs = np.linspace(0, size, n + 1)
    xx, yy = np.meshgrid(xs, xs)
    zz = np.zeros_like(xx) if height is None else height(xx, yy)
    positions = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1).astype(np.float32)
    corner_verts = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            corner_verts += [a, a + 1, a + n + 2, a + n + 1]
    corner_verts = np.array(corner_verts)
    face_offsets = np.arange(0, len(corner_verts) + 1, 4)
    p = positions[corner_verts].astype(np.float64)
    if height is None:
        normals = np.tile([0.0, 0.0, 1.0], (len(corner_verts), 1))
    else:
        eps = 1e-4
        dzdx = (height(p[:, 0] + eps, p[:, 1]) - height(p[:, 0] - eps, p[:, 1])) / (2 * eps)
        dzdy = (height(p[:, 0], p[:, 1] + eps) - height(p[:, 0], p[:, 1] - eps)) / (2 * eps)
        normals = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    uvs = p[:, :2] if uv is None else np.stack(uv(p[:, 0], p[:, 1]), axis=1)
    return positions, corner_verts, face_offsets, normals.astype(np.float32), uvs.astype(np.float32)


def bump(x, y):
    return 0.3 * np.sin(2.0 * x) * np.cos(3.0 * y)


def angle_deg(a, b):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(axis=-1)))


# --------------------------------------------------------------------------------------------------
# Analytic planes


@pytest.mark.parametrize(
    "uv, tangent, sign",
    [
        (lambda x, y: (x, y), (1, 0, 0), 1),
        (lambda x, y: (-x, y), (-1, 0, 0), -1),  # mirrored in u: left-handed
        (lambda x, y: (y, -x), (0, 1, 0), 1),  # rotated 90 degrees
        (lambda x, y: (y, x), (0, 1, 0), -1),  # swapped axes: mirrored
        (lambda x, y: (2 * x + 0.3, 0.5 * y - 4), (1, 0, 0), 1),  # scaled and offset UVs
    ],
)
def test_flat_plane_tangent_is_the_u_direction(uv, tangent, sign):
    tangents, signs = mikktspace(*grid(uv=uv))
    assert tangents.dtype == np.float32 and signs.dtype == np.float32
    assert angle_deg(tangents, tangent).max() < 1e-3
    assert (signs == sign).all()


def test_rotating_the_mesh_rotates_the_tangents():
    positions, corner_verts, face_offsets, normals, uvs = grid(height=bump)
    tangents, signs = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    rotation = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])
    rotated = mikktspace((positions @ rotation.T).astype(np.float32), corner_verts, face_offsets,
                         (normals @ rotation.T).astype(np.float32), uvs)
    assert angle_deg(rotated[0], tangents @ rotation.T).max() < 0.01
    np.testing.assert_array_equal(rotated[1], signs)


def test_tangents_lie_in_the_tangent_plane_and_are_unit():
    positions, corner_verts, face_offsets, normals, uvs = grid(n=6, height=bump)
    tangents, _ = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0, atol=1e-6)
    assert np.abs((tangents * normals).sum(axis=1)).max() < 1e-5


def test_mirrored_half_is_left_handed():
    positions, corner_verts, face_offsets, normals, uvs = grid(n=4, uv=lambda x, y: (np.abs(x - 0.5), y))
    tangents, signs = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    face_center_x = positions[corner_verts].reshape(-1, 4, 3)[:, :, 0].mean(axis=1)
    corner_center_x = np.repeat(face_center_x, 4)
    assert (signs[corner_center_x > 0.5] == 1).all() and (signs[corner_center_x < 0.5] == -1).all()
    assert angle_deg(tangents[corner_center_x > 0.5], (1, 0, 0)).max() < 1e-3
    assert angle_deg(tangents[corner_center_x < 0.5], (-1, 0, 0)).max() < 1e-3


# --------------------------------------------------------------------------------------------------
# Invariants


def test_face_order_does_not_change_results():
    positions, corner_verts, face_offsets, normals, uvs = grid(n=6, height=bump,
                                                               uv=lambda x, y: (np.round(x * 2) / 2 + x, y))
    tangents, signs = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    rng = np.random.default_rng(3)
    order = rng.permutation(len(face_offsets) - 1)
    corners = np.concatenate([np.arange(face_offsets[f], face_offsets[f + 1]) for f in order])
    sizes = np.diff(face_offsets)[order]
    shuffled = mikktspace(positions, corner_verts[corners], np.append(0, np.cumsum(sizes)), normals[corners],
                          uvs[corners])
    assert angle_deg(shuffled[0], tangents[corners]).max() < 1e-4
    np.testing.assert_array_equal(shuffled[1], signs[corners])


def test_threaded_path_gives_identical_results(monkeypatch):
    args = grid(n=40, height=bump)
    serial = mikktspace(*args)
    monkeypatch.setattr(core, "_second_thread", lambda n_corners: True)
    threaded = mikktspace(*args)
    np.testing.assert_array_equal(serial[0], threaded[0])
    np.testing.assert_array_equal(serial[1], threaded[1])


def test_a_second_thread_only_for_big_meshes_and_an_idle_core(monkeypatch):
    monkeypatch.setattr(core.os, "cpu_count", lambda: 8)
    monkeypatch.setattr(core.os, "getloadavg", lambda: (2.0, 2.0, 2.0))
    assert not core._second_thread(core._THREAD_MIN_CORNERS - 1)
    assert core._second_thread(core._THREAD_MIN_CORNERS)
    monkeypatch.setattr(core.os, "getloadavg", lambda: (7.0, 7.0, 7.0))  # no core to spare
    assert not core._second_thread(10 * core._THREAD_MIN_CORNERS)


def test_error_while_the_worker_waits_is_raised_not_hung(monkeypatch):
    monkeypatch.setattr(core, "_second_thread", lambda n_corners: True)
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    positions = np.stack([np.cos(angles), np.sin(angles), np.zeros(6)], axis=1).astype(np.float32)
    args = (positions, np.arange(6), [0, 6], np.tile(np.float32([0, 0, 1]), (6, 1)), positions[:, :2])
    with pytest.raises(TangentError, match="wrong number of triangles"):
        mikktspace(*args, corner_tris=np.array([[0, 1, 2]]))


def test_hash_collisions_change_nothing(monkeypatch):
    # Every row hashing alike forces the exact fallbacks of the weld and of the edge pairing.
    args = grid(n=4, height=bump, uv=lambda x, y: (np.abs(x - 0.5), y))
    positions = args[0].copy()
    positions[3] = positions[4]  # a degenerate triangle, so the corner weld runs too
    args = (positions,) + args[1:]
    expected = mikktspace(*args)
    monkeypatch.setattr(core, "_hash_rows", lambda words: np.zeros(len(words), np.uint64))
    collided = mikktspace(*args)
    np.testing.assert_array_equal(collided[0], expected[0])
    np.testing.assert_array_equal(collided[1], expected[1])


@pytest.mark.parametrize("uv", [None, lambda x, y: (np.abs(x - 0.5), y), lambda x, y: (y, x)])
def test_groups_over_face_corners_equal_groups_over_triangle_corners(monkeypatch, uv):
    # Clean tri/quad meshes find their groups over face corners; the triangle stages must agree bit for bit,
    # mirrored islands (groups split by orientation) and triangles among the quads included.
    positions, corner_verts, face_offsets, normals, uvs = grid(n=6, height=bump, uv=uv)
    # Split the first quad row into triangles.
    faces = [corner_verts[a:b].tolist() for a, b in zip(face_offsets[:-1], face_offsets[1:])]
    corners = [list(range(a, b)) for a, b in zip(face_offsets[:-1], face_offsets[1:])]
    new_faces, new_corners = [], []
    for k, (face, corner) in enumerate(zip(faces, corners)):
        if k < 6:
            new_faces += [face[:3], [face[0], face[2], face[3]]]
            new_corners += [corner[:3], [corner[0], corner[2], corner[3]]]
        else:
            new_faces.append(face)
            new_corners.append(corner)
    order = np.concatenate(new_corners)
    args = (positions, np.concatenate(new_faces), np.cumsum([0] + [len(f) for f in new_faces]), normals[order],
            uvs[order])
    used = []
    face_groups = core._face_groups
    monkeypatch.setattr(core, "_face_groups", lambda *a: used.append(1) or face_groups(*a))
    on_faces = mikktspace(*args)
    assert used, "this mesh should take the face-corner stages"
    monkeypatch.setattr(core, "_pair_face_edges", lambda *a: None)
    on_triangles = mikktspace(*args)
    assert len(used) == 1
    np.testing.assert_array_equal(on_faces[0].view(np.uint32), on_triangles[0].view(np.uint32))
    np.testing.assert_array_equal(on_faces[1], on_triangles[1])


def test_edge_keys_too_wide_for_the_sort_key_pair_the_same(monkeypatch):
    # Millions of vertices leave no room for the exact edge key beside the half-edge index: a hash of it is
    # sorted instead. Here 3 bits of hash for 200 edges: nearly all collide, and collisions must change nothing.
    args = grid(n=6, height=bump, uv=lambda x, y: (np.abs(x - 0.5), y))
    expected = mikktspace(*args)
    n_half_edges = 3 * 2 * 36
    monkeypatch.setattr(core, "_PACKED_KEY_BITS", (n_half_edges - 1).bit_length() + 3)
    face_groups = core._face_groups
    used = []
    monkeypatch.setattr(core, "_face_groups", lambda *a: used.append(1) or face_groups(*a))
    hashed = mikktspace(*args)
    np.testing.assert_array_equal(hashed[0], expected[0])
    np.testing.assert_array_equal(hashed[1], expected[1])
    # Collisions are not non-manifold edges: the face-corner stages still run.
    assert used


def test_duplicate_vertices_weld_like_one_vertex():
    positions, corner_verts, face_offsets, normals, uvs = grid(n=4, height=bump)
    merged = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    # Give the upper half of the faces their own copies of the middle row of vertices.
    middle = np.arange(10, 15)
    copies = np.arange(len(positions), len(positions) + len(middle))
    split_positions = np.concatenate([positions, positions[middle]])
    split_verts = corner_verts.copy()
    upper = np.arange(len(corner_verts)) >= 8 * 4
    for old, new in zip(middle, copies):
        split_verts[upper & (corner_verts == old)] = new
    split = mikktspace(split_positions, split_verts, face_offsets, normals, uvs)
    np.testing.assert_array_equal(split[0], merged[0])
    np.testing.assert_array_equal(split[1], merged[1])


def test_ngon_without_corner_tris_is_fan_triangulated():
    # A convex hexagon: the fan from corner 0 is a valid tessellation.
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    positions = np.stack([np.cos(angles), np.sin(angles), 0.1 * np.cos(3 * angles)], axis=1).astype(np.float32)
    corner_verts = np.arange(6)
    normals = np.tile(np.float32([0, 0, 1]), (6, 1))
    uvs = positions[:, :2] * 0.5 + 0.5
    fan = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])
    with_tris = mikktspace(positions, corner_verts, [0, 6], normals, uvs, corner_tris=fan)
    without = mikktspace(positions, corner_verts, [0, 6], normals, uvs)
    np.testing.assert_array_equal(with_tris[0], without[0])
    assert angle_deg(without[0], (1, 0, 0)).max() < 2.0


# --------------------------------------------------------------------------------------------------
# Hard cases


def single_triangles(positions, uvs, normal=(0.0, 0.0, 1.0)):
    positions = np.asarray(positions, np.float32)
    n = len(positions)
    return (positions, np.arange(n), np.arange(0, n + 1, 3), np.tile(np.float32(normal), (n, 1)),
            np.asarray(uvs, np.float32))


def test_triangle_with_equal_uvs_gets_the_fallback():
    args = single_triangles([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0.5, 0.5)] * 3)
    tangents, signs = mikktspace(*args)
    np.testing.assert_array_equal(tangents, np.tile(np.float32([1, 0, 0]), (3, 1)))
    np.testing.assert_array_equal(signs, [-1, -1, -1])


def test_triangle_with_collinear_uvs_gets_the_fallback():
    args = single_triangles([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0.1, 0.1), (0.2, 0.2), (0.4, 0.4)])
    tangents, signs = mikktspace(*args)
    np.testing.assert_array_equal(tangents, np.tile(np.float32([1, 0, 0]), (3, 1)))
    np.testing.assert_array_equal(signs, [-1, -1, -1])


def test_zero_uv_area_triangle_joins_its_neighbours_group_and_orientation():
    # A mirrored triangle (sign -1) and, across its edge 0-3, a triangle whose UVs are collinear but weld
    # with its neighbour's at vertices 0 and 3.
    positions = np.float32([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)])
    corner_verts = np.array([0, 1, 3, 0, 3, 2])
    uvs = np.float32([(1, 0), (0, 0), (0, 1), (1, 0), (0, 1), (0.5, 0.5)])  # u = 1 - x: mirrored
    normals = np.tile(np.float32([0, 0, 1]), (6, 1))
    tangents, signs = mikktspace(positions, corner_verts, [0, 3, 6], normals, uvs)
    np.testing.assert_array_equal(signs[:5], [-1] * 5)
    # Corners welded to the good triangle share its groups; it alone contributes.
    np.testing.assert_array_equal(tangents[3], tangents[0])
    np.testing.assert_array_equal(tangents[4], tangents[2])
    assert angle_deg(tangents[:5], (-1, 0, 0)).max() < 1e-3
    # Vertex 2's corner has no triangle with usable UVs in its group: MikkTSpace's fallback.
    np.testing.assert_array_equal(tangents[5], [1, 0, 0])
    assert signs[5] == -1


def _open_fan(order):
    """Four flat triangles around the origin, chained by shared edges: A (UVs = xy), X and Y (collinear UVs:
    zero UV area) and B (mirrored UVs), in the given face order. Returns the mikktspace arguments and each
    letter's corner at the origin."""
    o, p1, p2, p3, p4, p5 = (0, 0, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0), (0, -1, 0), (1, -1, 0)
    uv = {o: (0, 0), p1: (1, 0), p2: (0, 1), p3: (0, 2), p4: (0, 3), p5: (1, 3)}
    faces = {"A": (o, p1, p2), "X": (o, p2, p3), "Y": (o, p3, p4), "B": (o, p4, p5)}
    corners = [v for letter in order for v in faces[letter]]
    args = single_triangles(corners, [uv[v] for v in corners])
    return args, {letter: 3 * k for k, letter in enumerate(order)}


@pytest.mark.parametrize("order, earliest", [("AXYB", "A"), ("BYXA", "B"), ("XBYA", "B"), ("YAXB", "A")])
def test_zero_uv_area_triangles_take_the_earliest_group_reaching_them_even_through_each_other(order, earliest):
    # Around the origin the group of the earlier of A and B floods X and Y (they adopt its orientation) and
    # stops at the other: Y takes the earliest group's orientation even where it touches only X and the other
    # group (issue 14: it took the directly adjacent group's).
    args, at_origin = _open_fan(order)
    tangents, signs = mikktspace(*args)
    other = "B" if earliest == "A" else "A"
    want_sign = 1 if earliest == "A" else -1
    for letter in "XY":
        assert signs[at_origin[letter]] == want_sign, (order, letter)
        np.testing.assert_array_equal(tangents[at_origin[letter]], tangents[at_origin[earliest]])
    assert signs[at_origin[other]] == -want_sign
    assert signs[at_origin[earliest]] == want_sign


def test_degenerate_triangle_copies_the_space_of_its_welded_neighbour():
    positions, corner_verts, face_offsets, normals, uvs = grid(n=2, height=bump)
    base = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    # A sliver triangle on existing corners: two of its corners coincide in position (and weld).
    sliver = np.array([0, 1, 1])
    tri_verts = corner_verts[sliver]
    args = (positions, np.append(corner_verts, tri_verts), np.append(face_offsets, face_offsets[-1] + 3),
            np.concatenate([normals, normals[sliver]]), np.concatenate([uvs, uvs[sliver]]))
    tangents, signs = mikktspace(*args)
    np.testing.assert_array_equal(tangents[:-3], base[0])
    np.testing.assert_array_equal(tangents[-3:], base[0][sliver])
    np.testing.assert_array_equal(signs[-3:], base[1][sliver])


def test_quad_with_one_degenerate_triangle_fills_its_missing_corner():
    # Corners 1 and 2 coincide: split 0-2 leaves triangle (0, 2, 3) good and (0, 1, 2) degenerate.
    positions = np.float32([(0, 0, 0), (1, 0, 0), (1, 0, 0), (0, 1, 0)])
    args = (positions, np.arange(4), [0, 4], np.tile(np.float32([0, 0, 1]), (4, 1)),
            np.float32([(0, 0), (1, 0), (1, 0.001), (0, 1)]))
    tangents, signs = mikktspace(*args)
    assert angle_deg(tangents, (1, 0, 0)).max() < 0.1
    assert (signs == 1).all()


def test_all_degenerate_mesh_gives_the_fallback_everywhere():
    args = single_triangles([(0, 0, 0), (0, 0, 0), (1, 0, 0)], [(0, 0), (1, 0), (0, 1)])
    tangents, signs = mikktspace(*args)
    np.testing.assert_array_equal(tangents, np.tile(np.float32([1, 0, 0]), (3, 1)))
    np.testing.assert_array_equal(signs, [-1, -1, -1])


def test_non_manifold_edge_pairs_in_face_order():
    # Three triangles on edge 0-1; the first two (opposite windings) pair, the third stays alone.
    positions = np.float32([(0, 0, 0), (1, 0, 0), (0.5, 1, 0), (0.5, -1, 0), (0.5, -1, 0.5)])
    corner_verts = np.array([0, 1, 2, 1, 0, 3, 1, 0, 4])
    uvs = positions[corner_verts][:, :2]
    weld = core._row_ids(core._corner_words(corner_verts, np.tile(np.float32([0, 0, 1]), (9, 1)),
                                            np.ascontiguousarray(uvs)))
    a, b = core._pair_edges(weld[np.arange(9).reshape(3, 3)])
    pairs = {frozenset(p) for p in zip(a.tolist(), b.tolist())}
    assert frozenset((0, 3)) in pairs
    assert not any(6 in p for p in pairs)
    tangents, signs = mikktspace(positions, corner_verts, [0, 3, 6, 9], np.tile(np.float32([0, 0, 1]), (9, 1)),
                                 uvs)
    assert np.isfinite(tangents).all()


def test_far_and_tiny_meshes_match_the_unit_mesh():
    args = grid(n=4, size=2.0, height=bump)
    reference = mikktspace(*args)
    for scale, offset in ((1.0, 1e4), (1e-4, 0.0)):
        positions = (args[0].astype(np.float64) * scale + offset).astype(np.float32)
        tangents, signs = mikktspace(positions, *args[1:])
        assert np.isfinite(tangents).all()
        np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0, atol=1e-6)
        np.testing.assert_array_equal(signs, reference[1])
        # float32 positions 1e4 m out resolve ~1 mm on a 2 m grid; the tangent follows the quantized mesh.
        assert angle_deg(tangents, reference[0]).max() < (0.5 if offset else 1e-3)


def test_fast_acos_matches_blender_error_bound():
    x = np.linspace(-1, 1, 200001, dtype=np.float32)
    err = np.abs(fast_acos(x).astype(np.float64) - np.arccos(x.astype(np.float64)))
    assert err.max() < 5e-5
    assert fast_acos(np.float32([1.0]))[0] == 0
    assert fast_acos(np.float32([0.5]))[0] != np.float32(np.arccos(np.float32(0.5)))  # the approximation


# --------------------------------------------------------------------------------------------------
# Errors


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which, word", [(0, "positions"), (4, "UVs")])
def test_non_finite_input_is_a_tangent_error(bad, which, word):
    args = list(grid())
    args[which] = args[which].copy()
    args[which][2, 1] = bad
    with pytest.raises(TangentError, match=word):
        mikktspace(*args)


def test_missing_uvs_is_a_tangent_error():
    args = list(grid())
    args[4] = None
    with pytest.raises(TangentError, match="no UV map"):
        mikktspace(*args)


@pytest.mark.parametrize(
    "index, value",
    [
        (0, np.zeros((5, 2))),  # positions not (V, 3)
        (1, np.array([0, 1, 99, 2])),  # vertex index out of range
        (2, np.array([0, 2, 4])),  # face offsets not ending at the corner count, faces under 3 corners
        (3, np.zeros((3, 3))),  # normal count differs from corner count
        (4, np.zeros((64, 3))),  # UVs not (L, 2)
    ],
)
def test_bad_shapes_are_tangent_errors(index, value):
    args = list(grid(n=4))
    args[index] = value
    with pytest.raises(TangentError):
        mikktspace(*args)


def test_tangent_error_is_a_value_error():
    assert issubclass(TangentError, ValueError)


# --------------------------------------------------------------------------------------------------
# No NaN, whatever the input


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    collapse=st.floats(0, 1),
    uv_snap=st.sampled_from([0.0, 0.25, 0.5]),
)
def test_outputs_are_finite_and_unit_or_fallback(seed, collapse, uv_snap):
    rng = np.random.default_rng(seed)
    positions, corner_verts, face_offsets, normals, uvs = grid(n=3, height=bump)
    # Collapse random vertices onto others and snap UVs to a coarse lattice: degenerate and zero-area faces.
    victims = rng.random(len(positions)) < collapse * 0.5
    positions = positions.copy()
    positions[victims] = positions[rng.integers(0, len(positions), victims.sum())]
    if uv_snap:
        uvs = (np.round(uvs / uv_snap) * uv_snap).astype(np.float32)
    normals = np.where(rng.random((len(normals), 1)) < 0.3, np.float32([0, 0, 1]), normals).astype(np.float32)
    tangents, signs = mikktspace(positions, corner_verts, face_offsets, normals, uvs)
    assert np.isfinite(tangents).all()
    assert set(np.unique(signs)) <= {-1.0, 1.0}
    lengths = np.linalg.norm(tangents, axis=1)
    # Unit, or MikkTSpace's zero vector where a group's contributions cancel exactly.
    assert (np.isclose(lengths, 1, atol=1e-5) | (lengths == 0)).all()

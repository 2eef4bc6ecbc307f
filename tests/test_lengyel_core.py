"""bake.tangents.lengyel without Blender: known answers, agreement with MikkTSpace where both must agree, and the
contract it shares with mikktspace."""

import numpy as np
import pytest

from bumplab.bake.metrics import angle_between_deg
from bumplab.bake.tangents import TangentError, lengyel, mikktspace


def grid(n, surface, uv_of, smooth_normal):
    """An n x n quad grid over parameters (a, b) in [0, 1]²: positions surface(a, b), UVs uv_of(a, b), corner
    normals smooth_normal(a, b). Returns the mikktspace arguments and the (a, b) of every corner."""
    a, b = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    a, b = a.ravel(), b.ravel()
    faces = [(j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i)
             for j in range(n) for i in range(n)]
    corner_verts = np.array(faces).ravel()
    ca, cb = a[corner_verts], b[corner_verts]
    mesh = {"positions": surface(a, b).astype(np.float32), "corner_verts": corner_verts,
            "face_offsets": np.arange(0, len(corner_verts) + 1, 4),
            "corner_normals": smooth_normal(ca, cb).astype(np.float32),
            "corner_uvs": uv_of(ca, cb).astype(np.float32)}
    return mesh, ca, cb


def plane(a, b):
    return np.stack([2 * a - 0.3, 1.5 * b + 0.2 * a, np.zeros_like(a)], axis=1)


def up(a, b):
    return np.tile([0.0, 0.0, 1.0], (len(a), 1))


@pytest.mark.parametrize("jacobian", [((0.3, 0.1), (-0.05, 0.4)), ((-0.5, 0.0), (0.2, 0.7)), ((1.0, 2.0), (0.0, 1.5))])
def test_affine_uvs_on_a_plane_give_the_exact_tangent_and_sign(jacobian):
    # uv = J (x, y) + c: dP/du is the first column of J^-1, the sign that of det J.
    jacobian = np.array(jacobian)

    def uv_of(a, b):
        xy = plane(a, b)[:, :2]
        return xy @ jacobian.T + np.array([0.1, -0.2])

    mesh, _, _ = grid(5, plane, uv_of, up)
    tangents, signs = lengyel(**mesh)
    dp_du = np.append(np.linalg.inv(jacobian)[:, 0], 0.0)
    expected = dp_du / np.linalg.norm(dp_du)
    np.testing.assert_allclose(tangents, np.broadcast_to(expected, tangents.shape), atol=1e-6)
    assert (signs == np.sign(np.linalg.det(jacobian))).all()
    # MikkTSpace must agree here: every triangle has the same tangent.
    mikk_tangents, mikk_signs = mikktspace(**mesh)
    assert angle_between_deg(tangents, mikk_tangents).max() < 1e-3
    np.testing.assert_array_equal(signs, mikk_signs)


def test_tilted_normal_gram_schmidt():
    # Corner normals tilted towards +x: the tangent is dP/du made perpendicular to them, still unit length.
    def tilted(a, b):
        n = np.tile([0.3, 0.0, 1.0], (len(a), 1))
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    mesh, _, _ = grid(3, plane, lambda a, b: plane(a, b)[:, :2], tilted)
    tangents, _ = lengyel(**mesh)
    n = mesh["corner_normals"]
    np.testing.assert_allclose(np.einsum("ij,ij->i", tangents, n), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0, atol=1e-6)
    t = np.array([1.0, 0.0, 0.0]) - n[0] * n[0, 0]
    np.testing.assert_allclose(tangents, np.broadcast_to(t / np.linalg.norm(t), tangents.shape), atol=1e-6)


def cylinder(a, b):
    return np.stack([np.cos(2 * np.pi * a), np.sin(2 * np.pi * a), 2 * b], axis=1)


def cylinder_normal(a, b):
    return np.stack([np.cos(2 * np.pi * a), np.sin(2 * np.pi * a), np.zeros_like(a)], axis=1)


def sphere(a, b):
    # Latitudes from -80 to 80 degrees: no poles.
    lat = np.radians(-80 + 160 * b)
    lon = 2 * np.pi * a
    return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)


def cross_split_grid(n, surface, normal):
    """An n x n grid over (a, b) with every cell split into 4 triangles at its centre, UV = (a, b): mirror
    symmetric across the meridian (constant a) through every vertex and every cell centre."""
    a, b = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    ca, cb = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    a, b = np.concatenate([a.ravel(), ca.ravel()]), np.concatenate([b.ravel(), cb.ravel()])
    tris = []
    for j in range(n):
        for i in range(n):
            v00, v10 = j * (n + 1) + i, j * (n + 1) + i + 1
            v01, v11 = v00 + n + 1, v10 + n + 1
            c = (n + 1) ** 2 + j * n + i
            tris += [(c, v00, v10), (c, v10, v11), (c, v11, v01), (c, v01, v00)]
    corner_verts = np.array(tris).ravel()
    ca, cb = a[corner_verts], b[corner_verts]
    mesh = {"positions": surface(a, b).astype(np.float32), "corner_verts": corner_verts,
            "face_offsets": np.arange(0, len(corner_verts) + 1, 3),
            "corner_normals": normal(ca, cb).astype(np.float32),
            "corner_uvs": np.stack([ca, cb], axis=1).astype(np.float32)}
    return mesh, ca


@pytest.mark.parametrize("surface, normal", [(cylinder, cylinder_normal), (sphere, sphere)])
def test_agrees_with_mikktspace_where_symmetry_fixes_the_tangent(surface, normal):
    # u = longitude: away from the UV seam (u = 0 and 1) the triangles around every vertex mirror each other
    # across its meridian plane, so both methods must give the direction of increasing longitude, whatever
    # their weighting.
    mesh, ca = cross_split_grid(24, surface, normal)
    tangents, signs = lengyel(**mesh)
    mikk_tangents, mikk_signs = mikktspace(**mesh)
    lon = 2 * np.pi * ca
    east = np.stack([-np.sin(lon), np.cos(lon), np.zeros_like(lon)], axis=1)
    interior = (ca > 1e-6) & (ca < 1 - 1e-6)
    assert angle_between_deg(tangents, east)[interior].max() < 0.01
    assert angle_between_deg(mikk_tangents, east)[interior].max() < 0.01
    assert (signs == 1).all() and (mikk_signs == 1).all()


def test_differs_from_mikktspace_where_triangle_sizes_differ():
    # A fan of 6 triangles around a vertex, of very different sizes, with UVs not affine in the positions: the
    # unweighted sum of raw dP/du (Lengyel) and the angle-weighted sum of unit ones (MikkTSpace) part ways.
    angles = np.array([0.0, 0.4, 1.9, 2.5, 3.6, 5.0])
    radii = np.array([1.0, 0.3, 2.0, 0.5, 1.5, 0.8])
    rim = np.stack([radii * np.cos(angles), radii * np.sin(angles), np.zeros(6)], axis=1)
    positions = np.concatenate([[[0.0, 0.0, 0.0]], rim]).astype(np.float32)
    uv_of_vertex = positions[:, :2] + 0.3 * positions[:, :2] ** 2
    corner_verts = np.array([[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)]).ravel()
    args = (positions, corner_verts, np.arange(0, 19, 3), np.tile(np.float32([0, 0, 1]), (18, 1)),
            uv_of_vertex[corner_verts].astype(np.float32))
    centre = corner_verts == 0
    assert angle_between_deg(lengyel(*args)[0], mikktspace(*args)[0])[centre].min() > 1.0


def mirrored_pair(mirrored_uvs):
    """Two triangles mirrored across x = 0 that share the edge x = 0; the second's corner UVs are given."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], np.float32)
    corner_verts = np.array([0, 1, 2, 0, 2, 3])
    uvs = np.array([[0, 0], [1, 0], [0, 1]] + mirrored_uvs, np.float32)
    return positions, corner_verts, [0, 3, 6], np.tile(np.float32([0, 0, 1]), (6, 1)), uvs


def test_uv_seam_splits_vertices():
    # The mirrored triangle's UVs moved apart (a seam): the shared vertices are two renderer vertices, so
    # nothing cancels and each triangle keeps its own tangent.
    tangents, signs = lengyel(*mirrored_pair([[2, 0], [2, 1], [3, 0]]))
    np.testing.assert_allclose(tangents, [[1, 0, 0]] * 3 + [[-1, 0, 0]] * 3, atol=1e-6)
    np.testing.assert_array_equal(signs, [1, 1, 1, -1, -1, -1])


def test_mirrored_triangles_sharing_a_vertex_cancel_to_the_fallback():
    # Equal UVs on the shared edge: the two dP/du cancel at the shared vertices (MikkTSpace keeps them apart in
    # orientation groups; Lengyel cannot), and those corners fall back.
    args = mirrored_pair([[0, 0], [0, 1], [1, 0]])
    tangents, signs = lengyel(*args)
    assert np.isfinite(tangents).all()
    np.testing.assert_allclose(tangents[[0, 2, 3, 4]], np.broadcast_to([1, 0, 0], (4, 3)), atol=1e-6)
    assert (signs[[0, 2, 3, 4]] == 1).all()
    np.testing.assert_allclose(tangents[[1, 5]], [[1, 0, 0], [-1, 0, 0]], atol=1e-6)
    np.testing.assert_array_equal(signs[[1, 5]], [1, -1])
    np.testing.assert_array_equal(mikktspace(*args)[1], [1, 1, 1, -1, -1, -1])


def test_no_uv_area_falls_back_to_a_unit_perpendicular():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    for normal in ([0, 0, 1], [1, 0, 0]):
        normals = np.tile(np.float32(normal), (3, 1))
        tangents, signs = lengyel(positions, [0, 1, 2], [0, 3], normals, np.zeros((3, 2), np.float32))
        np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(tangents @ np.float32(normal), 0.0, atol=1e-6)
        assert (signs == 1).all()


def test_negative_zero_welds_with_positive_zero():
    mesh, _, _ = grid(2, plane, lambda a, b: plane(a, b)[:, :2] * 0.3, up)
    reference = lengyel(**mesh)
    flipped = dict(mesh)
    flipped["corner_normals"] = mesh["corner_normals"].copy()
    flipped["corner_normals"][::2, 0] = -0.0
    np.testing.assert_array_equal(lengyel(**flipped)[0], reference[0])


def test_ngons_use_the_render_triangles_and_outputs_match_mikktspace_shapes():
    # A convex pentagon: its fan and the given corner_tris (a different fan) give the same planar answer, and
    # the rows of corner_tris for small faces are ignored.
    angles = np.linspace(0, 2 * np.pi, 5, endpoint=False)
    positions = np.stack([np.cos(angles), np.sin(angles), np.zeros(5)], axis=1).astype(np.float32)
    uvs = (positions[:, :2] * 0.4 + 0.5).astype(np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (5, 1))
    tris = np.array([[1, 2, 3], [1, 3, 4], [1, 4, 0]])
    tangents, signs = lengyel(positions, np.arange(5), [0, 5], normals, uvs, corner_tris=tris)
    assert tangents.shape == (5, 3) and tangents.dtype == np.float32
    assert signs.shape == (5,) and signs.dtype == np.float32
    np.testing.assert_allclose(tangents, np.broadcast_to([1, 0, 0], (5, 3)), atol=1e-6)
    mikk = mikktspace(positions, np.arange(5), [0, 5], normals, uvs, corner_tris=tris)
    assert mikk[0].shape == tangents.shape and mikk[1].shape == signs.shape


@pytest.mark.parametrize("change, message", [
    (dict(corner_uvs=None), "no UV map"),
    (dict(corner_verts=[0, 1, 7]), "index"),
    (dict(face_offsets=[0, 2]), "face_offsets"),
])
def test_invalid_input_raises_like_mikktspace(change, message):
    args = {"positions": np.eye(3, dtype=np.float32), "corner_verts": [0, 1, 2], "face_offsets": [0, 3],
            "corner_normals": np.tile(np.float32([0, 0, 1]), (3, 1)),
            "corner_uvs": np.array([[0, 0], [1, 0], [0, 1]], np.float32)}
    args.update(change)
    for method in (lengyel, mikktspace):
        with pytest.raises(TangentError, match=message):
            method(**args)

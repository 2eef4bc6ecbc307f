"""Fuzzing BumpLab's MikkTSpace against Blender's `Mesh.calc_tangents()`: random meshes, shrinking, regressions.

A case is a small tri/quad mesh as arrays (``positions`` (V, 3) float32, ``corner_verts`` (L,), ``face_sizes``
(F,) of 3 or 4, ``corner_uvs`` (L, 2) float32, ``smooth`` (F,) bool, ``corner_normals`` (L, 3) float32 custom
normals or None for Blender's own). `random_case(seed)` draws one from a seed alone, so a seed names a case on
every machine. Positions and UVs sit on coarse grids, so coincident vertices, collinear and zero-area faces,
equal and collinear UVs (zero UV area) are common; mirrored UV islands meet unmirrored ones on shared vertices,
seams are collapsed to zero UV width, faces are shuffled, their corners rotated and some windings flipped. Some
cases get custom normals from a few directions (so normals weld, split, and make contributions cancel) and
signed zeros (Blender welds on bits, compares positions as floats). `random_clean_case(seed)` draws meshes
whose triangles are all good (continuous UVs, jittered positions), which BumpLab groups over face corners.

`mismatch(case)` builds the case as a Blender mesh, reads it as BumpLab does and compares BumpLab's tangents
with `calc_tangents()` on the same mesh (the oracle); `shrink` removes faces and vertices while a mismatch
remains; `save_case` writes the minimal mesh as a JSON regression file that `load_case` reads back exactly
(float32 values are exact in JSON's doubles).
"""

import json
import os

import numpy as np

UV_NAME = "UVMap"

# Oracle agreement, as in tests/test_tangents_blender.py: angle in degrees, length difference.
MAX_ANGLE_DEG = 0.01
MAX_LENGTH_DIFF = 1e-5


# --------------------------------------------------------------------------------------------------
# Random cases


def random_case(seed):
    """A random tri/quad mesh case from an integer seed (see the module docstring)."""
    rng = np.random.default_rng(seed)
    if rng.random() < 0.65:
        positions, faces = _grid_faces(rng)
    else:
        positions, faces = _soup_faces(rng)
    uvs = _corner_uvs(rng, positions, faces)
    faces, uvs = _reorder(rng, faces, uvs)
    r = rng.random()
    n_faces = len(faces)
    smooth = np.ones(n_faces, bool) if r < 0.6 else np.zeros(n_faces, bool) if r < 0.75 else rng.random(n_faces) < 0.5
    corner_verts = [v for face in faces for v in face]
    normals = _custom_normals(rng, len(positions), corner_verts) if rng.random() < 0.25 else None
    case = _case(positions, faces, np.concatenate(uvs), smooth, normals)
    if rng.random() < 0.25:
        _sign_zeros(rng, case)
    return case


def random_clean_case(seed):
    """A random mesh without the hard cases' coarse grids: jittered grid positions, continuous UVs (with mirrored
    islands, seams, shuffled faces and flipped windings), so its triangles are good and BumpLab groups over face
    corners; the fuzzing checks that path here."""
    rng = np.random.default_rng([seed, 1])
    nx, ny = (int(n) for n in rng.integers(1, 8, 2))
    x0 = -nx if rng.random() < 0.5 else 0
    xx, yy = np.meshgrid(np.arange(x0, nx + 1) * 0.5, np.arange(ny + 1) * 0.5)
    positions = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    positions += rng.uniform(-0.1, 0.1, positions.shape)
    width = xx.shape[1]
    faces = []
    for j in range(ny):
        for i in range(width - 1):
            a = j * width + i
            quad = [a, a + 1, a + 1 + width, a + width]
            faces += [quad] if rng.random() < 0.7 else [quad[:3], [quad[0], quad[2], quad[3]]]
    uvs = []
    scale = rng.uniform(0.3, 2.0)
    for face in faces:
        uv = positions[face][:, :2] * scale
        if x0 and positions[face][:, 0].mean() < 0:
            uv[:, 0] = -uv[:, 0]  # a mirrored island sharing the vertices on x = 0
        if rng.random() < 0.1:
            uv += 1.0  # an island of its own
        uvs.append(uv)
    faces, uvs = _reorder(rng, faces, uvs)
    smooth = np.ones(len(faces), bool) if rng.random() < 0.8 else rng.random(len(faces)) < 0.5
    return _case(positions, faces, np.concatenate(uvs), smooth)


def _case(positions, faces, corner_uvs, smooth, corner_normals=None):
    return {
        "positions": np.asarray(positions, np.float32).reshape(-1, 3),
        "corner_verts": np.array([v for face in faces for v in face], np.int64),
        "face_sizes": np.array([len(face) for face in faces], np.int64),
        "corner_uvs": np.asarray(corner_uvs, np.float32).reshape(-1, 2),
        "smooth": np.asarray(smooth, bool),
        "corner_normals": None if corner_normals is None else np.asarray(corner_normals, np.float32).reshape(-1, 3),
    }


# The 26 directions to the neighbours of a cube cell, normalized in float32.
_DIRECTIONS = np.stack(np.meshgrid(*[[-1.0, 0.0, 1.0]] * 3), axis=-1).reshape(-1, 3)
_DIRECTIONS = np.delete(_DIRECTIONS, 13, axis=0)
_DIRECTIONS = (_DIRECTIONS / np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)).astype(np.float32)


def _custom_normals(rng, n_verts, corner_verts):
    """Per corner a direction from _DIRECTIONS: shared by a vertex's corners, with some corners split off."""
    per_vertex = _DIRECTIONS[rng.integers(0, len(_DIRECTIONS), n_verts)][corner_verts]
    split = rng.random(len(corner_verts)) < rng.choice([0.0, 0.2])
    per_vertex[split] = _DIRECTIONS[rng.integers(0, len(_DIRECTIONS), int(split.sum()))]
    return per_vertex


def _sign_zeros(rng, case):
    """Turn the zeros of some vertices' positions and some corners' UVs into -0.0, in place."""
    for name in ("positions", "corner_uvs"):
        values = case[name]
        rows = rng.random(len(values)) < 0.5
        values[rows] = np.where(values[rows] == 0, np.float32(-0.0), values[rows])


def _grid_faces(rng):
    """A height-field grid on a 0.5 lattice, some quads split, some faces dropped, some vertices moved onto
    a neighbour (coincident) or between two (collinear); optionally spanning x < 0 for a mirror line at 0."""
    nx, ny = (int(n) for n in rng.integers(1, 6, 2))
    x0 = -nx if rng.random() < 0.5 else 0
    xs = np.arange(x0, nx + 1) * 0.5
    ys = np.arange(ny + 1) * 0.5
    xx, yy = np.meshgrid(xs, ys)
    zz = rng.integers(0, 3, xx.shape) * 0.5 * (rng.random() < 0.7)
    positions = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    n_verts = len(positions)
    moved = np.flatnonzero(rng.random(n_verts) < 0.12)
    for v in moved.tolist():
        other = int(rng.integers(0, n_verts))
        if rng.random() < 0.5:
            positions[v] = positions[other]
        else:
            positions[v] = (positions[v] + positions[other]) / 2
    width = len(xs)
    faces = []
    split_share = rng.choice([0.0, 0.3, 1.0])
    for j in range(ny):
        for i in range(len(xs) - 1):
            if rng.random() < 0.08:
                continue
            a = j * width + i
            quad = [a, a + 1, a + 1 + width, a + width]
            if rng.random() < split_share:
                if rng.random() < 0.5:
                    faces += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
                else:
                    faces += [[quad[0], quad[1], quad[3]], [quad[1], quad[2], quad[3]]]
            else:
                faces.append(quad)
    if not faces:
        faces.append([0, 1, 1 + width])
    return positions, faces


def _soup_faces(rng):
    """Triangles and quads over a few points of a coarse 3-D lattice, some of them at the same position:
    non-manifold and unconnected faces, twisted quads."""
    lattice = np.stack(np.meshgrid(*[np.arange(3) * 0.5] * 2, np.arange(2) * 0.5), axis=-1).reshape(-1, 3)
    n_verts = int(rng.integers(4, 12))
    positions = lattice[rng.integers(0, len(lattice), n_verts)]
    faces = []
    for _ in range(int(rng.integers(1, 16))):
        size = 3 if rng.random() < 0.6 else 4
        faces.append(rng.choice(n_verts, size, replace=False).tolist())
    return positions, faces


def _corner_uvs(rng, positions, faces):
    """Per face a (size, 2) UV array: a planar map snapped to a coarse grid, or lattice UVs per vertex or per
    corner, then mirrored islands, collapsed seams, offset islands and collapsed UV edges."""
    axes = rng.permutation(3)[:2]
    scale = rng.choice([0.5, 1.0, 2.0])
    step = rng.choice([0.25, 0.5])
    mode = rng.choice(["planar", "vertex lattice", "corner lattice"], p=[0.6, 0.2, 0.2])
    if mode == "planar":
        vertex_uv = np.round(positions[:, axes] * scale / step) * step
    else:
        vertex_uv = rng.integers(0, 3, (len(positions), 2)) * 0.5
    mirror_at = rng.choice([None, 0.0, 0.5]) if rng.random() < 0.6 else None
    collapse = rng.random() < 0.35
    band = rng.choice([0.0, 0.25, 0.5])
    out = []
    for face in faces:
        uv = vertex_uv[face].copy()
        if mode == "corner lattice":
            uv = rng.integers(0, 3, (len(face), 2)) * 0.5
        centre = positions[face].mean(axis=0)
        if mirror_at is not None and centre[0] < mirror_at:
            # A mirrored island: u reflected, so the UV winding flips against the positions.
            uv[:, 0] = 2 * mirror_at - uv[:, 0]
        if collapse and abs(centre[0] - band) <= 0.25:
            uv[:, 0] = band  # a seam collapsed to zero UV width
        if rng.random() < 0.1:
            uv += rng.integers(1, 3) * np.float64(1.0)  # an island of its own: corners split, not welded
        if rng.random() < 0.08:
            a, b = rng.choice(len(face), 2, replace=False)
            uv[a] = uv[b]  # a UV edge collapsed to a point
        out.append(uv)
    return out


def _reorder(rng, faces, uvs):
    """Shuffle the faces, rotate some faces' corners and flip some windings (UVs move with their corners)."""
    order = rng.permutation(len(faces))
    rotate = rng.random() < 0.5
    flip_share = rng.choice([0.0, 0.1])
    new_faces, new_uvs = [], []
    for f in order.tolist():
        corners = np.arange(len(faces[f]))
        if rotate:
            corners = np.roll(corners, -int(rng.integers(0, len(corners))))
        if rng.random() < flip_share:
            corners = corners[::-1]
        new_faces.append([faces[f][c] for c in corners.tolist()])
        new_uvs.append(uvs[f][corners])
    return new_faces, new_uvs


def face_offsets(case):
    return np.concatenate([[0], np.cumsum(case["face_sizes"])]).astype(np.int64)


def case_faces(case):
    """The faces as lists of corner indices."""
    offsets = face_offsets(case)
    return [list(range(a, b)) for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist())]


def subcase(case, keep_faces):
    """The case with only the given faces (in their order) and only the vertices they use, renumbered."""
    faces = case_faces(case)
    corners = np.array([c for f in keep_faces for c in faces[f]], np.int64)
    used, corner_verts = np.unique(case["corner_verts"][corners], return_inverse=True)
    return {
        "positions": case["positions"][used],
        "corner_verts": corner_verts.ravel().astype(np.int64),
        "face_sizes": case["face_sizes"][list(keep_faces)],
        "corner_uvs": case["corner_uvs"][corners],
        "smooth": case["smooth"][list(keep_faces)],
        "corner_normals": None if case["corner_normals"] is None else case["corner_normals"][corners],
    }


def case_features(case):
    """What a case contains, as counts: faces by kind and the hard cases the fuzzing is for."""
    offsets = face_offsets(case)
    sizes = case["face_sizes"]
    first = offsets[:-1]
    pos = case["positions"][case["corner_verts"]].astype(np.float64)
    uv = case["corner_uvs"].astype(np.float64)

    def fan(values, k):
        """Corner k of every face's fan triangles (0, 1, 2) and, for quads, (0, 2, 3)."""
        tri0 = values[first + np.array([0, 1, 2])[k]]
        quads = sizes == 4
        tri1 = values[first[quads] + np.array([0, 2, 3])[k]]
        return np.concatenate([tri0, tri1])

    p = [fan(pos, k) for k in range(3)]
    t = [fan(uv, k) for k in range(3)]
    d1, d2 = t[1] - t[0], t[2] - t[0]
    uv_area = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    area = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]), axis=1)
    coincident = (p[0] == p[1]).all(1) | (p[0] == p[2]).all(1) | (p[1] == p[2]).all(1)
    # Position edges of three or more faces.
    corner_pos = np.unique(pos, axis=0, return_inverse=True)[1].ravel()
    nxt = np.arange(len(pos)) + 1
    nxt[offsets[1:] - 1] = first
    edges = np.sort(np.stack([corner_pos, corner_pos[nxt]], axis=1), axis=1)
    _, edge_faces = np.unique(edges, axis=0, return_counts=True)
    signed_zero = sum(int((np.signbit(case[k]) & (case[k] == 0)).sum()) for k in ("positions", "corner_uvs"))
    return {
        "triangles": int((sizes == 3).sum()),
        "quads": int((sizes == 4).sum()),
        "zero UV area": int((uv_area == 0).sum()),
        "mirrored UVs": int((uv_area < 0).sum()),
        "coincident positions": int(coincident.sum()),
        "collinear positions": int(((area == 0) & ~coincident).sum()),
        "non-manifold edges": int((edge_faces > 2).sum()),
        "signed zeros": signed_zero,
        "custom normals": int(case["corner_normals"] is not None),
    }


# --------------------------------------------------------------------------------------------------
# Against the oracle


def blender_mesh(case, name="bumplab_fuzz"):
    """A new mesh datablock (not linked to any object) holding the case, built with foreach_set."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(case["positions"]))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(case["positions"], np.float32).ravel())
    mesh.loops.add(len(case["corner_verts"]))
    mesh.loops.foreach_set("vertex_index", np.ascontiguousarray(case["corner_verts"], np.int32))
    mesh.polygons.add(len(case["face_sizes"]))
    mesh.polygons.foreach_set("loop_start", face_offsets(case)[:-1].astype(np.int32))
    mesh.update(calc_edges=True)
    mesh.uv_layers.new(name=UV_NAME)
    mesh.uv_layers[UV_NAME].data.foreach_set("uv", np.ascontiguousarray(case["corner_uvs"], np.float32).ravel())
    mesh.polygons.foreach_set("use_smooth", np.ascontiguousarray(case["smooth"], bool))
    if case["corner_normals"] is not None:
        # A FLOAT_VECTOR corner attribute of this name is read as free custom normals, bit for bit.
        mesh.attributes.new("custom_normal", 'FLOAT_VECTOR', 'CORNER')
        mesh.attributes["custom_normal"].data.foreach_set("vector", case["corner_normals"].ravel())
    mesh.update()
    return mesh


def oracle_tangents(mesh, uv_name=UV_NAME):
    """(tangents (L, 3), signs (L,)) from Blender's `calc_tangents()`."""
    # An explicit uvmap="" fails ("UV Map \"\" not found") in 4.5, 5.0 and 5.3: always name the map.
    mesh.calc_tangents(uvmap=uv_name)
    n = len(mesh.loops)
    tangents = np.empty(n * 3, np.float32)
    signs = np.empty(n, np.float32)
    mesh.loops.foreach_get("tangent", tangents)
    mesh.loops.foreach_get("bitangent_sign", signs)
    mesh.free_tangents()
    return tangents.reshape(-1, 3), signs


def angles_deg(a, b):
    """Angle between rows in degrees, float64 atan2(|a x b|, a . b)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), (a * b).sum(axis=1)))


def differences(ours, theirs):
    """What differs between two (tangents, signs) results: a dict of the corners off in angle, in sign and
    in length (each an index array), and the largest angle."""
    tangents, signs = ours
    want_tangents, want_signs = theirs
    angles = angles_deg(tangents, want_tangents)
    lengths = np.abs(np.linalg.norm(tangents, axis=1) - np.linalg.norm(want_tangents, axis=1))
    return {
        "angle": np.flatnonzero(~(angles < MAX_ANGLE_DEG)),
        "sign": np.flatnonzero(signs != want_signs),
        "length": np.flatnonzero(~(lengths <= MAX_LENGTH_DIFF)),
        "max_angle": float(np.nan_to_num(angles, nan=180.0).max(initial=0.0)),
    }


def mismatch(case):
    """None when BumpLab agrees with `calc_tangents()` on every corner of the case, else a one-line summary."""
    import bpy

    from ..bake.tangents import mikktspace
    from ..blender.tangents import mesh_arrays

    mesh = blender_mesh(case)
    try:
        ours = mikktspace(**mesh_arrays(mesh, UV_NAME))
        theirs = oracle_tangents(mesh)
    finally:
        bpy.data.meshes.remove(mesh)
    diff = differences(ours, theirs)
    if not (len(diff["angle"]) or len(diff["sign"]) or len(diff["length"])):
        return None
    return (f"{len(diff['angle'])} corners off in angle (max {diff['max_angle']:.3g} deg), "
            f"{len(diff['sign'])} in sign, {len(diff['length'])} in length")


# --------------------------------------------------------------------------------------------------
# Shrinking


def shrink(case, fails):
    """A smaller case on which `fails(case)` still holds: faces removed in halving chunks, then one by one,
    until no single face can go (each kept face is needed for the failure)."""
    keep = list(range(len(case["face_sizes"])))
    chunk = max(1, len(keep) // 2)
    while True:
        removed = False
        start = 0
        while start < len(keep):
            trial = keep[:start] + keep[start + chunk:]
            if trial and fails(subcase(case, trial)):
                keep, removed = trial, True
            else:
                start += chunk
        if chunk > 1:
            chunk //= 2
        elif not removed:
            break
    return subcase(case, keep)


# --------------------------------------------------------------------------------------------------
# Regression files


def save_case(path, case, description):
    """Write the case as JSON (faces as vertex lists, a UV per corner, one row a line), atomically."""
    faces = case_faces(case)
    fields = {
        "positions": case["positions"].tolist(),
        "faces": [[int(case["corner_verts"][c]) for c in face] for face in faces],
        "corner_uvs": case["corner_uvs"].tolist(),
        "smooth": [bool(s) for s in case["smooth"]],
    }
    if case["corner_normals"] is not None:
        fields["corner_normals"] = case["corner_normals"].tolist()
    # float32 -> Python float is exact, and JSON keeps every double (and -0.0) exactly.
    lines = [f" {json.dumps('description')}: {json.dumps(description)}"]
    for name, rows in fields.items():
        body = ",\n".join(f"  {json.dumps(row)}" for row in rows)
        lines.append(f" {json.dumps(name)}: [\n{body}\n ]")
    tmp = f"{path}.tmp"
    with open(tmp, "w") as handle:
        handle.write("{\n" + ",\n".join(lines) + "\n}\n")
    os.replace(tmp, path)


def load_case(path):
    """(case, description) from a file `save_case` wrote."""
    with open(path) as handle:
        data = json.load(handle)
    case = _case(data["positions"], data["faces"], data["corner_uvs"], data["smooth"], data.get("corner_normals"))
    return case, data["description"]

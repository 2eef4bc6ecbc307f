"""Meshes for the tangent tests, and Blender's own MikkTSpace (`Mesh.calc_tangents()`) as the oracle.

Builders take no arguments, create one object in the current scene and return it. Tri/quad meshes go in
`TRI_QUAD_CORPUS` (oracle: `calc_tangents()` on the mesh itself); meshes with n-gons in `NGON_CORPUS` (oracle:
`calc_tangents()` on `triangulated_ngon_copy`).
"""

import bmesh
import bpy
import numpy as np

from bumplab.benchmarks.tangent_fuzz import UV_NAME, angles_deg, oracle_tangents  # noqa: F401 (used by tests)


# --------------------------------------------------------------------------------------------------
# Oracle (`oracle_tangents`: Blender's calc_tangents read out with foreach_get) and measures


def read_attribute(mesh, name, width):
    attribute = mesh.attributes[name]
    out = np.empty(len(attribute.data) * width, np.float32)
    attribute.data.foreach_get("vector" if width == 3 else "value", out)
    return out.reshape(-1, 3) if width == 3 else out


def corner_normals(mesh):
    out = np.empty(len(mesh.loops) * 3, np.float32)
    mesh.corner_normals.foreach_get("vector", out)
    return out.reshape(-1, 3)


# --------------------------------------------------------------------------------------------------
# Helpers


def link(mesh, name=None):
    obj = bpy.data.objects.new(name or mesh.name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def mesh_from_arrays(name, verts, faces, corner_uvs, smooth=True, free_normals=None):
    """A mesh from vertex positions, faces (vertex index lists) and one UV per corner in face order."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in verts], [], [tuple(f) for f in faces])
    mesh.uv_layers.new(name=UV_NAME)
    mesh.uv_layers[UV_NAME].data.foreach_set("uv", np.asarray(corner_uvs, np.float32).ravel())
    mesh.polygons.foreach_set("use_smooth", [smooth] * len(mesh.polygons))
    if free_normals is not None:
        set_free_normals(mesh, free_normals)
    mesh.update()
    return mesh


def set_free_normals(mesh, normals):
    """Exact corner normals: a FLOAT_VECTOR `custom_normal` corner attribute is read as free custom normals."""
    old = mesh.attributes.get("custom_normal")
    if old is not None:
        mesh.attributes.remove(old)
    mesh.attributes.new("custom_normal", 'FLOAT_VECTOR', 'CORNER')
    mesh.attributes["custom_normal"].data.foreach_set("vector", np.asarray(normals, np.float32).ravel())


def shade_smooth(obj):
    obj.data.polygons.foreach_set("use_smooth", [True] * len(obj.data.polygons))
    obj.data.update()
    return obj


def active_primitive(op, **kwargs):
    op(**kwargs)
    return bpy.context.view_layer.objects.active


def applied(obj, modifier_type, **settings):
    """The object with one modifier added and applied through the evaluated mesh (no operator context)."""
    modifier = obj.modifiers.new(modifier_type.lower(), modifier_type)
    for key, value in settings.items():
        setattr(modifier, key, value)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph))
    obj.modifiers.clear()
    old = obj.data
    obj.data = mesh
    bpy.data.meshes.remove(old)
    return obj


def grid_arrays(n, size=1.0, z=None):
    """An n x n quad grid: (verts, faces, corner_uvs) with UVs = xy / size."""
    xs = np.linspace(0, size, n + 1)
    verts = [(x, y, 0.0 if z is None else z(x, y)) for y in xs for x in xs]
    faces = []
    uvs = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            face = [a, a + 1, a + n + 2, a + n + 1]
            faces.append(face)
            uvs.extend((verts[v][0] / size, verts[v][1] / size) for v in face)
    return verts, faces, uvs


def bumpy(x, y):
    return 0.2 * np.sin(3 * x) * np.cos(2 * y)


# --------------------------------------------------------------------------------------------------
# Tri/quad corpus


def cube():
    return active_primitive(bpy.ops.mesh.primitive_cube_add, calc_uvs=True)


def uv_sphere():
    return shade_smooth(active_primitive(bpy.ops.mesh.primitive_uv_sphere_add, calc_uvs=True))


def suzanne():
    return shade_smooth(active_primitive(bpy.ops.mesh.primitive_monkey_add, calc_uvs=True))


def torus():
    return shade_smooth(active_primitive(bpy.ops.mesh.primitive_torus_add, generate_uvs=True))


def cone_pole_fan():
    return shade_smooth(
        active_primitive(bpy.ops.mesh.primitive_cone_add, vertices=24, end_fill_type='TRIFAN', calc_uvs=True)
    )


def mirrored_shared_uvs():
    """Half a sphere mirrored in x with unmirrored UVs: half the corners are left-handed, and the seam's
    vertices are shared by a mirrored and an unmirrored island."""
    obj = shade_smooth(active_primitive(bpy.ops.mesh.primitive_uv_sphere_add, segments=24, ring_count=12,
                                        calc_uvs=True))
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bmesh.ops.delete(bm, geom=[v for v in bm.verts if v.co.x < -1e-5], context='VERTS')
    bm.to_mesh(obj.data)
    bm.free()
    return applied(obj, 'MIRROR', use_mirror_merge=True, use_mirror_u=False)


def custom_split_normals():
    obj = uv_sphere()
    mesh = obj.data
    rng = np.random.default_rng(7)
    normals = np.array([v.normal[:] for v in mesh.vertices]) + rng.normal(0, 0.15, (len(mesh.vertices), 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    mesh.normals_split_custom_set_from_vertices(normals.tolist())
    return obj


def mixed_flat_smooth():
    obj = uv_sphere()
    flags = (np.arange(len(obj.data.polygons)) % 3 != 0).tolist()
    obj.data.polygons.foreach_set("use_smooth", flags)
    obj.data.update()
    return obj


def subdivided_cube_islands():
    """A cube's six UV islands through two subdivision levels: seams everywhere, all quads."""
    return shade_smooth(applied(cube(), 'SUBSURF', levels=2, render_levels=2))


def subdivided_suzanne():
    return applied(suzanne(), 'SUBSURF', levels=1, render_levels=1)


def far_from_origin():
    """A bumpy grid 1e4 m from the origin (float32 resolves ~1 mm there)."""
    verts, faces, uvs = grid_arrays(8, size=2.0, z=bumpy)
    verts = [(x + 1e4, y - 1e4, z + 1e4) for x, y, z in verts]
    return link(mesh_from_arrays("far_from_origin", verts, faces, uvs))


def tiny_scale():
    verts, faces, uvs = grid_arrays(8, size=2.0, z=bumpy)
    verts = [(x * 1e-4, y * 1e-4, z * 1e-4) for x, y, z in verts]
    return link(mesh_from_arrays("tiny_scale", verts, faces, uvs))


def _grid_with(name, edit):
    """A bumpy smooth 4 x 4 grid after edit(verts, faces, uvs) mutates the lists (UVs are per corner)."""
    verts, faces, uvs = grid_arrays(4, size=1.0, z=bumpy)
    verts, faces, uvs = [list(v) for v in verts], [list(f) for f in faces], [list(u) for u in uvs]
    edit(verts, faces, uvs)
    return link(mesh_from_arrays(name, verts, faces, uvs))


def zero_area_triangle():
    """Two quads turned into a triangle with two coincident positions and one with collinear positions."""
    def edit(verts, faces, uvs):
        verts.append(list(verts[6]))  # coincides with vertex 6
        faces.append([6, 7, len(verts) - 1])
        uvs.extend([[0.4, 0.3], [0.6, 0.3], [0.5, 0.35]])
        mid = [(a + b) / 2 for a, b in zip(verts[7], verts[8])]
        verts.append(mid)  # on the segment 7-8: zero area, no equal positions
        faces.append([7, 8, len(verts) - 1])
        uvs.extend([[0.5, 0.25], [0.75, 0.25], [0.6, 0.3]])
    return _grid_with("zero_area_triangle", edit)


def equal_uv_triangle():
    """A quad split into two triangles, one of them with all three UVs equal."""
    def edit(verts, faces, uvs):
        k = 5
        face = faces.pop(k)
        face_uvs = [uvs.pop(4 * k) for _ in range(4)]
        faces.insert(k, [face[0], face[1], face[2]])
        faces.insert(k + 1, [face[0], face[2], face[3]])
        new_uvs = face_uvs[:3] + [face_uvs[0]] * 3
        for i, uv in enumerate(new_uvs):
            uvs.insert(4 * k + i, uv)
    return _grid_with("equal_uv_triangle", edit)


def collinear_uv_quad():
    """One quad whose four UVs lie on a line."""
    def edit(verts, faces, uvs):
        k = 9
        for i in range(4):
            uvs[4 * k + i] = [0.5 + 0.1 * i, 0.5 + 0.05 * i]
    return _grid_with("collinear_uv_quad", edit)


def duplicate_vertices():
    """A grid whose middle row of vertices is duplicated for the upper faces (same positions, unmerged)."""
    def edit(verts, faces, uvs):
        row = range(10, 15)
        remap = {}
        for v in row:
            remap[v] = len(verts)
            verts.append(list(verts[v]))
        for f in faces[8:]:
            for i, v in enumerate(f):
                f[i] = remap.get(v, v)
    return _grid_with("duplicate_vertices", edit)


def non_manifold_edge():
    """A fin: two extra quads on one interior grid edge, so that edge has four faces."""
    def edit(verts, faces, uvs):
        a, b = 6, 7
        for height in (0.3, -0.3):
            top_a = len(verts)
            verts.append([verts[a][0], verts[a][1] + 0.1, verts[a][2] + height])
            verts.append([verts[b][0], verts[b][1] + 0.1, verts[b][2] + height])
            faces.append([a, b, top_a + 1, top_a])
            uvs.extend([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3]])
    return _grid_with("non_manifold_edge", edit)


def uv_pole_fan():
    """A smooth cone-like fan whose centre corners all share one UV (a pole in UV space)."""
    n = 12
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    verts = [(0.0, 0.0, 0.5)] + [(np.cos(a), np.sin(a), 0.0) for a in angles]
    faces = [[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]
    uvs = []
    for i in range(n):
        uvs.extend([(0.5, 1.0), (i / n, 0.0), ((i + 1) / n, 0.0)])
    return link(mesh_from_arrays("uv_pole_fan", verts, faces, uvs))


def mirror_line_column():
    """A bumpy grid of 7 x 4 quads with UVs u = |x|, v = y (mirrored at x = 0): the middle quad column straddles
    the mirror line, so its UVs have zero area between groups of both orientations (issue 14: 8 wrong signs)."""
    xs = np.linspace(-1, 1, 8)
    ys = np.linspace(0, 1, 5)
    verts = [(x, y, 0.15 * np.cos(2 * x) * np.sin(3 * y)) for y in ys for x in xs]
    faces, uvs = [], []
    for j in range(len(ys) - 1):
        for i in range(len(xs) - 1):
            a = j * len(xs) + i
            face = [a, a + 1, a + 1 + len(xs), a + len(xs)]
            faces.append(face)
            uvs.extend((abs(verts[v][0]), verts[v][1]) for v in face)
    return link(mesh_from_arrays("mirror_line_column", verts, faces, uvs))


TRI_QUAD_CORPUS = {
    "cube": cube,
    "uv_sphere": uv_sphere,
    "suzanne": suzanne,
    "torus": torus,
    "cone_pole_fan": cone_pole_fan,
    "mirrored_shared_uvs": mirrored_shared_uvs,
    "custom_split_normals": custom_split_normals,
    "mixed_flat_smooth": mixed_flat_smooth,
    "subdivided_cube_islands": subdivided_cube_islands,
    "subdivided_suzanne": subdivided_suzanne,
    "far_from_origin": far_from_origin,
    "tiny_scale": tiny_scale,
    "zero_area_triangle": zero_area_triangle,
    "equal_uv_triangle": equal_uv_triangle,
    "collinear_uv_quad": collinear_uv_quad,
    "duplicate_vertices": duplicate_vertices,
    "non_manifold_edge": non_manifold_edge,
    "uv_pole_fan": uv_pole_fan,
    "mirror_line_column": mirror_line_column,
}


# --------------------------------------------------------------------------------------------------
# N-gon corpus


def ngon_cylinder():
    """A smooth cylinder with 16-gon caps."""
    return shade_smooth(
        active_primitive(bpy.ops.mesh.primitive_cylinder_add, vertices=16, end_fill_type='NGON', calc_uvs=True)
    )


def concave_ngon_slab():
    """A flat star-shaped (concave) 10-gon with planar UVs, beside quads, flat shaded."""
    n = 5
    star = []
    for i in range(2 * n):
        r = 1.0 if i % 2 == 0 else 0.45
        a = np.pi * i / n
        star.append((r * np.cos(a), r * np.sin(a), 0.0))
    verts = star + [(x * 1.3, y * 1.3, -0.2) for x, y, _ in star]
    faces = [list(range(2 * n))]
    m = 2 * n
    for i in range(m):
        j = (i + 1) % m
        faces.append([j, i, m + i, m + j])
    uvs = []
    for face in faces:
        uvs.extend(((verts[v][0] + 1.5) / 3, (verts[v][1] + 1.5) / 3) for v in face)
    return link(mesh_from_arrays("concave_ngon_slab", verts, faces, uvs, smooth=False))


def _dissolved_suzanne(edge_ok):
    """Suzanne, smooth, with every 7th manifold edge that passes edge_ok(edge, uv_layer) dissolved."""
    obj = suzanne()
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    uv = bm.loops.layers.uv.active
    edges = [e for e in bm.edges if e.is_manifold and e.index % 7 == 0 and edge_ok(e, uv)]
    bmesh.ops.dissolve_edges(bm, edges=edges, use_verts=False)
    bm.to_mesh(obj.data)
    bm.free()
    return obj


def _uv_continuous(edge, uv):
    a, b = edge.link_loops
    return a[uv].uv == b.link_loop_next[uv].uv and a.link_loop_next[uv].uv == b[uv].uv


def ngon_suzanne_mix():
    """Suzanne with some faces merged into n-gons inside UV islands."""
    return _dissolved_suzanne(_uv_continuous)


def ngon_suzanne_across_seams():
    """Suzanne with faces merged across UV seams and the mirror seam: some n-gons flip UV orientation inside,
    so the triangles of one n-gon corner can disagree."""
    return _dissolved_suzanne(lambda edge, uv: True)


NGON_CORPUS = {
    "ngon_cylinder": ngon_cylinder,
    "concave_ngon_slab": concave_ngon_slab,
    "ngon_suzanne_mix": ngon_suzanne_mix,
}


def triangulated_ngon_copy(mesh, uv_name=UV_NAME):
    """A copy in which every n-gon is replaced by its loop_triangles (quads and tris kept, in face order),
    with UVs and corner normals copied exactly. Returns (copy, corner_of_copy) mapping copy corners to
    corners of `mesh`."""
    n_corners = len(mesh.loops)
    loop_start = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", loop_start)
    sizes = np.diff(np.append(loop_start, n_corners))
    tris = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", tris)
    tris = tris.reshape(-1, 3)
    tri_face = np.empty(len(mesh.loop_triangles), np.int32)
    mesh.loop_triangles.foreach_get("polygon_index", tri_face)
    corner_verts = np.empty(n_corners, np.int32)
    mesh.loops.foreach_get("vertex_index", corner_verts)

    faces_corners = []
    tris_of_face = {}
    for t, f in enumerate(tri_face.tolist()):
        tris_of_face.setdefault(f, []).append(tris[t].tolist())
    for f, (start, size) in enumerate(zip(loop_start.tolist(), sizes.tolist())):
        if size <= 4:
            faces_corners.append(list(range(start, start + size)))
        else:
            faces_corners.extend(tris_of_face[f])
    corner_of_copy = np.array([c for face in faces_corners for c in face], np.int64)

    uvs = np.empty(n_corners * 2, np.float32)
    mesh.uv_layers[uv_name].data.foreach_get("uv", uvs)
    uvs = uvs.reshape(-1, 2)
    positions = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", positions)
    normals = corner_normals(mesh)

    copy = bpy.data.meshes.new(mesh.name + "_triangulated")
    copy.vertices.add(len(mesh.vertices))
    copy.vertices.foreach_set("co", positions)
    copy.loops.add(len(corner_of_copy))
    copy.loops.foreach_set("vertex_index", corner_verts[corner_of_copy])
    copy.polygons.add(len(faces_corners))
    copy.polygons.foreach_set("loop_start", np.cumsum([0] + [len(f) for f in faces_corners[:-1]]))
    copy.update(calc_edges=True)
    copy.uv_layers.new(name=uv_name)
    copy.uv_layers[uv_name].data.foreach_set("uv", uvs[corner_of_copy].ravel())
    set_free_normals(copy, normals[corner_of_copy])
    copy.update()
    return copy, corner_of_copy

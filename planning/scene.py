"""What the planner reads from Blender: the objects to plan, the cameras and frames that render them, and
each mesh's triangles and outline edges in camera space (foreach_get, no per-vertex Python).

The frames are the scene's range (every frame_step) when anything in the scene moves, else the current
frame; the camera of a frame is the one its timeline markers bind (the last marker at or before the frame),
else the scene camera.
"""

import math

import bpy
import numpy as np

from .. import compat
from ..bake.parallax import pom_texture_reads
from ..blender.images import image_height
from ..blender.mesh import edges, mean_edge_length, resolve_uv_map
from ..blender.texel_density import texel_density
from ..errors import PlanError, SetupError, UVMapError
from ..setup import modifiers, techniques
from ..shading import material_setup
from . import frustum, model

MAX_FRAMES = 500  # longer ranges are sampled evenly
PLAN_KEY = "bumplab_plan"  # on an object: the setup the last applied plan gave it (planning.apply)


# -- objects ---------------------------------------------------------------------------------------------------

def _uses_image(material, image):
    """Does the material read `image`: an Image Texture node at the top level or inside a node group?"""
    trees, seen = [material.node_tree], set()
    while trees:
        tree = trees.pop()
        if tree is None or tree.as_pointer() in seen:
            continue
        seen.add(tree.as_pointer())
        for node in tree.nodes:
            if getattr(node, "image", None) == image:
                return True
            if node.type == 'GROUP':
                trees.append(node.node_tree)
    return False


def planned_objects(scene):
    """Mesh objects with a BumpLab height material (a BumpLab setup, nodes or modifiers, or the height image),
    and those an applied plan gave nothing (NONE cleared their setup; they stay planned)."""
    image = scene.bumplab.height_image
    found = []
    for obj in sorted(scene.objects, key=lambda o: o.name):
        if obj.type != 'MESH':
            continue
        materials = [slot.material for slot in obj.material_slots if slot.material is not None]
        if any(material_setup.has_setup(m) or (image is not None and _uses_image(m, image)) for m in materials) \
                or modifiers.has_modifiers(obj) or PLAN_KEY in obj:
            found.append(obj)
    return found


def _is_animated(obj):
    while obj is not None:
        if (obj.animation_data is not None and obj.animation_data.action is not None) or len(obj.constraints):
            return True
        obj = obj.parent
    return False


def frames(scene, objects):
    """The frames to look at: the range when a camera, a planned object or a camera marker changes over it."""
    cameras = [o for o in scene.objects if o.type == 'CAMERA']
    markers = [m for m in scene.timeline_markers if m.camera is not None]
    moving = any(_is_animated(o) for o in [*cameras, *objects]) or len({m.camera.name for m in markers}) > 1
    if not moving:
        return [scene.frame_current]
    every = list(range(scene.frame_start, scene.frame_end + 1, max(scene.frame_step, 1)))
    if len(every) > MAX_FRAMES:
        every = sorted({every[int(i)] for i in np.linspace(0, len(every) - 1, MAX_FRAMES)})
    return every


def camera_at(scene, frame):
    """The camera rendering `frame`: bound by markers (the last one at or before it, else the first), else
    the scene camera."""
    markers = sorted((m for m in scene.timeline_markers if m.camera is not None), key=lambda m: m.frame)
    if not markers:
        return scene.camera
    before = [m for m in markers if m.frame <= frame]
    return (before[-1] if before else markers[0]).camera


def camera_view(scene, camera):
    """frustum.View of a camera object with the scene's render size."""
    render = scene.render
    scale = render.resolution_percentage / 100.0
    width, height = max(int(render.resolution_x * scale), 1), max(int(render.resolution_y * scale), 1)
    data = camera.data
    fit = data.sensor_fit
    if fit == 'AUTO':
        along = max(width, height)
        sensor = data.sensor_width
    elif fit == 'HORIZONTAL':
        along, sensor = width, data.sensor_width
    else:
        along, sensor = height, data.sensor_height
    largest = max(width, height)
    centre = (data.shift_x * largest, data.shift_y * largest)
    if data.type == 'ORTHO':
        return frustum.View(True, along / data.ortho_scale, width, height, centre, data.clip_start, data.clip_end)
    return frustum.View(False, data.lens / sensor * along, width, height, centre, data.clip_start, data.clip_end)


# -- one mesh ------------------------------------------------------------------------------------------------

class MeshGeometry:
    """A mesh's object-space arrays the planner needs, read once."""

    def __init__(self, mesh):
        mesh.calc_loop_triangles()
        positions = np.empty(len(mesh.vertices) * 3, np.float64)
        mesh.vertices.foreach_get("co", positions)
        self.positions = positions.reshape(-1, 3)
        tris = np.empty(len(mesh.loop_triangles) * 3, np.int64)
        mesh.loop_triangles.foreach_get("vertices", tris)
        self.triangles = tris.reshape(-1, 3)
        tri_poly = np.empty(len(mesh.loop_triangles), np.int64)
        mesh.loop_triangles.foreach_get("polygon_index", tri_poly)
        self.tri_poly = tri_poly
        self.edges = edges(mesh)
        self._edge_faces(mesh)
        self.lower, self.upper = (self.positions.min(axis=0), self.positions.max(axis=0)) if len(positions) else \
            (np.zeros(3), np.zeros(3))

    def _edge_faces(self, mesh):
        """Per edge its first and second face (-1 for a boundary edge; non-manifold edges count as boundary)."""
        loop_edges = np.empty(len(mesh.loops), np.int64)
        mesh.loops.foreach_get("edge_index", loop_edges)
        totals = np.empty(len(mesh.polygons), np.int64)
        mesh.polygons.foreach_get("loop_total", totals)
        loop_faces = np.repeat(np.arange(len(totals)), totals)
        counts = np.bincount(loop_edges, minlength=len(self.edges))
        faces = loop_faces[np.argsort(loop_edges, kind="stable")]  # grouped by edge
        starts = np.cumsum(counts) - counts
        self.face0 = np.full(len(self.edges), -1, np.int64)
        self.face1 = np.full(len(self.edges), -1, np.int64)
        used, manifold = counts > 0, counts == 2
        self.face0[used] = faces[starts[used]]
        self.face1[manifold] = faces[starts[manifold] + 1]

    def mean_edge(self, matrix):
        return mean_edge_length(self.positions, self.edges, matrix)


def _unit(vectors):
    return vectors / np.maximum(np.linalg.norm(vectors, axis=-1, keepdims=True), 1e-30)


def _view_of_object(geometry, to_camera, view, heights, texel_m, mean_edge_m, camera_name, frame, inside):
    """model.view_stats for one object seen through one camera at one frame (to_camera: object -> camera)."""
    points = geometry.positions @ to_camera[:3, :3].T + to_camera[:3, 3]
    corners = points[geometry.triangles]
    tri_normals = _unit(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]))
    # Face normals for the outline: the area-weighted sum of each face's triangles.
    face_normals = np.zeros((int(geometry.tri_poly.max()) + 1 if len(geometry.tri_poly) else 0, 3))
    np.add.at(face_normals, geometry.tri_poly, np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]))
    face_normals = _unit(face_normals)
    face_centres = np.zeros_like(face_normals)
    np.add.at(face_centres, geometry.tri_poly, corners.mean(axis=1))
    face_centres /= np.maximum(np.bincount(geometry.tri_poly, minlength=len(face_normals)), 1)[:, None]
    silhouettes = None
    if len(geometry.edges) and len(face_normals):
        to_eye = np.array([0.0, 0.0, 1.0]) if view.ortho else -face_centres
        facing = np.einsum("ij,ij->i", face_normals, np.broadcast_to(to_eye, face_normals.shape)) > 0.0
        f0, f1 = geometry.face0, geometry.face1
        has0 = f0 >= 0
        outline = has0 & ((f1 < 0) | (facing[np.maximum(f0, 0)] != facing[np.maximum(f1, 0)]))
        normals = face_normals[f0[outline]] + np.where((f1[outline] >= 0)[:, None], face_normals[f1[outline]], 0.0)
        ends = points[geometry.edges[outline]]
        silhouettes = (ends[:, 0], ends[:, 1], _unit(normals))
    return model.view_stats(view, corners, tri_normals, heights, texel_m=texel_m, mean_edge_m=mean_edge_m,
                            silhouettes=silhouettes, camera=camera_name, frame=frame, inside=inside)


def _inverse(matrix):
    """The inverse of a 4x4 matrix_world, or None when it has none (a scale of zero on some axis)."""
    if not np.isfinite(matrix).all():
        return None
    scales = np.linalg.svd(matrix[:3, :3], compute_uv=False)
    if not scales.min() > 1e-9 * scales.max():
        return None
    return np.linalg.inv(matrix)


def _views_at(scene, camera, frame, objects, geometry, texel, heights, views):
    """Append each planned object's ViewStats through `camera` at the current frame to views[name]."""
    view = camera_view(scene, camera)
    camera_matrix = np.array(camera.matrix_world, np.float64)
    world_to_camera = _inverse(camera_matrix)
    if world_to_camera is None:
        raise PlanError(f"camera '{camera.name}' has a scale of zero (at frame {frame}), so it sees nothing "
                        "and its view cannot be computed")
    for obj in objects:
        if obj.name not in geometry:
            continue
        matrix = np.array(obj.matrix_world, np.float64)
        to_camera = world_to_camera @ matrix
        geo = geometry[obj.name]
        to_object = _inverse(matrix)
        inside = False
        if to_object is not None:
            eye = to_object @ np.append(camera_matrix[:3, 3], 1.0)
            inside = bool(np.all(eye[:3] >= geo.lower) and np.all(eye[:3] <= geo.upper))
        views[obj.name].append(_view_of_object(geo, to_camera, view, heights, texel[obj.name],
                                               geo.mean_edge(matrix), camera.name, frame, inside))


# -- the whole scene ------------------------------------------------------------------------------------------

def plan_scene(scene, budget_px=0.5, progress=None):
    """[entry dict] per planned object: object, technique, params, reason, predicted_error_px, material, worst.

    `progress`, if given, has `advance(label)`, called once per frame."""
    settings = scene.bumplab
    image = settings.height_image
    if image is None:
        raise PlanError("no height image: pick one in the BumpLab panel")
    if not (image.size[0] > 0 and image.size[1] > 0):
        raise PlanError(f"height image '{image.name}' has no pixels (is its file missing?)")
    if not any(o.type == 'CAMERA' for o in scene.objects):
        raise PlanError(f"scene '{scene.name}' has no camera")
    if not math.isfinite(settings.height_scale):
        raise PlanError(f"the height scale must be finite, got {settings.height_scale}")
    objects = planned_objects(scene)
    height = image_height(image)
    try:
        techniques.check_heights_finite(image, height)
    except SetupError as error:
        raise PlanError(str(error)) from None
    heights = model.height_stats(height, settings.height_scale)
    limit = compat.max_shader_texture_reads()
    max_steps = model.MAX_STEPS if limit is None else \
        min(model.MAX_STEPS, limit - pom_texture_reads(0, model.POM_REFINE))
    frame_list = frames(scene, objects)
    if all(camera_at(scene, frame) is None for frame in frame_list):
        raise PlanError("the scene has no active camera and no marker binds one")
    # A scene not shown in a window has no depsgraph until it is asked for in its own context; evaluated
    # here, before the texel sizes, so matrix_world includes changes made since the last update.
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        bpy.context.evaluated_depsgraph_get()
    geometry, texel, failed = {}, {}, {}
    for obj in objects:
        if obj.hide_render:
            failed[obj.name] = "it is hidden from rendering, so nothing is set up"
            continue
        if obj.data.is_editmode:
            raise PlanError(f"object '{obj.name}': its mesh is in Edit Mode; switch to Object Mode first")
        try:
            uv_map = resolve_uv_map(obj.data, settings.uv_map)
        except UVMapError as error:
            failed[obj.name] = f"it cannot be planned: {error}"
            continue
        try:
            texel[obj.name] = min(texel_density(obj, uv_map, tuple(image.size)).texel_size)
        except SetupError as error:
            # Broken data (NaN vertices or UVs, a scale of zero) is not a plan of NONE: say what is wrong.
            raise PlanError(f"object '{obj.name}' cannot be planned: {error}") from None
        geometry[obj.name] = MeshGeometry(obj.data)
    views = {obj.name: [] for obj in objects}
    saved_frame = scene.frame_current
    try:
        for frame in frame_list:
            scene.frame_set(frame)  # also evaluates matrix_world of objects made since the last update
            camera = camera_at(scene, frame)
            if camera is not None:
                _views_at(scene, camera, frame, objects, geometry, texel, heights, views)
            if progress is not None:
                progress.advance(f"frame {frame}")
    finally:
        if scene.frame_current != saved_frame:
            scene.frame_set(saved_frame)
    entries = []
    for obj in objects:
        material = obj.active_material
        if obj.name in failed:
            entries.append({"object": obj.name, "technique": "NONE", "params": {}, "predicted_error_px": 0.0,
                            "reason": failed[obj.name], "material": material and material.name,
                            "views": 0, "worst": {}})
            continue
        choice = model.choose(views[obj.name], heights, budget_px, max_steps=max_steps)
        entries.append({"object": obj.name, "technique": choice.technique, "params": choice.params,
                        "predicted_error_px": round(choice.predicted_px, 4), "reason": choice.reason,
                        "material": material.name if material is not None else None, "views": choice.views,
                        "worst": _rounded(choice.worst)})
    _share_materials(entries)
    return entries


def _rounded(value):
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return round(value, 4) if isinstance(value, float) else value


def _share_materials(entries):
    """One material takes one setup: objects sharing it take the costliest technique any of them needs. An object
    that needs nothing (NONE) keeps a material another object needs set up: only its own modifiers go."""
    by_material = {}
    for entry in entries:
        if entry["material"] is not None and entry["technique"] != "NONE":
            by_material.setdefault(entry["material"], []).append(entry)
    for name, group in by_material.items():
        top = max(group, key=lambda e: (model.TECHNIQUES.index(e["technique"]), e["params"].get("steps", 0),
                                        e["params"].get("subdivision", 0)))
        for entry in group:
            if entry is not top and (entry["technique"], entry["params"]) != (top["technique"], top["params"]):
                entry["technique"], entry["params"] = top["technique"], dict(top["params"])
                entry["reason"] += f"; it shares material '{name}' with '{top['object']}', so it takes " \
                                   f"{top['technique']} too"
    for entry in entries:
        group = by_material.get(entry["material"]) if entry["technique"] == "NONE" else None
        if group:
            # planning.apply leaves a shared material's setup alone and clears only this object's modifiers.
            entry["reason"] += f"; its material '{entry['material']}' keeps the setup of '{group[0]['object']}'"

"""The comparison scene: a 1 m square tile carrying a brick-and-rivet height map, seen by a camera 35° from
its normal and by a grazing one 80° from it (where parallax breaks down and silhouettes show).

It lives in its own scene, COMPARE_SCENE; building again replaces it.
"""

import math

import bmesh
import bpy

from .. import compat
from .building import look_at, mesh_from_bmesh, remove_scene

COMPARE_SCENE = "BumpLab Compare"
HEIGHT_SCALE = 0.03  # metres for a height value of 1
VIEWS = {"front": 35.0, "grazing": 80.0}  # camera angle from the tile's normal, degrees


def _tile_mesh():
    return mesh_from_bmesh("BumpLab Compare Tile", lambda bm: bmesh.ops.create_grid(
        bm, x_segments=1, y_segments=1, size=0.5, calc_uvs=True))


def build(height_path, *, height_scale=HEIGHT_SCALE):
    """Build (or rebuild) the comparison scene; returns (scene, tile object, height image)."""
    from mathutils import Vector

    remove_scene(COMPARE_SCENE)
    scene = bpy.data.scenes.new(COMPARE_SCENE)
    image = bpy.data.images.load(str(height_path), check_existing=False)
    image.colorspace_settings.is_data = True

    material = compat.new_node_material("BumpLab Compare Tile")
    bsdf = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (0.6, 0.45, 0.35, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.6
    tile = bpy.data.objects.new("BumpLab Compare Tile", _tile_mesh())
    tile.data.materials.append(material)
    scene.collection.objects.link(tile)

    target = Vector((0.0, 0.0, 0.0))
    for name, angle in VIEWS.items():
        camera = bpy.data.objects.new(f"BumpLab Compare {name}", bpy.data.cameras.new(f"BumpLab Compare {name}"))
        distance = 1.9 if name == "front" else 1.3
        theta = math.radians(angle)
        camera.location = (0.0, -distance * math.sin(theta), distance * math.cos(theta))
        look_at(camera, target)
        scene.collection.objects.link(camera)
        scene.camera = scene.camera or camera
    sun = bpy.data.objects.new("BumpLab Compare Sun", bpy.data.lights.new("BumpLab Compare Sun", 'SUN'))
    sun.data.energy = 4.0
    sun.rotation_euler = (math.radians(55.0), 0.0, math.radians(30.0))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.get(COMPARE_SCENE) or bpy.data.worlds.new(COMPARE_SCENE)
    world.color = (0.08, 0.08, 0.1)
    scene.world = world
    if hasattr(scene, "bumplab"):
        scene.bumplab.height_image = image
        scene.bumplab.height_scale = height_scale
    return scene, tile, image


def cameras(scene):
    """The scene's cameras by view name, in VIEWS order (any other camera after them, by its own name)."""
    found = {}
    for obj in sorted(scene.objects, key=lambda o: o.name):
        if obj.type == 'CAMERA':
            view = next((v for v in VIEWS if obj.name == f"BumpLab Compare {v}"), obj.name)
            found[view] = obj
    return dict(sorted(found.items(), key=lambda kv: list(VIEWS).index(kv[0]) if kv[0] in VIEWS else 99))

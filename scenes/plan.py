"""Scenes the planner is calibrated and checked on, each in its own scene with one camera, at a tiny size:

* "far": a 1 m tile 40 m away through a long lens: the height moves nothing by half a pixel (normal map).
* "floor": a 2 m floor made of one quad, seen close up at 40-70 degrees; all its corners are off-screen
  (parallax occlusion).
* "silhouette": the comparison tile seen at 80 degrees from 1.3 m: its far edge is an outline the height
  moves by pixels (displacement).
"""

import math

import bmesh
import bpy
from mathutils import Vector

from .. import compat
from ..bake.heightfields import bricks_and_rivets
from ..shading import material_setup
from .building import look_at, mesh_from_bmesh, remove_scene

RESOLUTION = (96, 72)
# name: (floor size m, UV repeats, height scale m, camera location, target, lens mm)
SCENES = {
    "far": (1.0, 1.0, 0.01, (0.0, -40.0 * math.sin(math.radians(35.0)), 40.0 * math.cos(math.radians(35.0))),
            (0.0, 0.0, 0.0), 600.0),
    "floor": (2.0, 1.0, 0.04, (0.0, -0.6, 0.5), (0.0, 0.6, 0.5 - 1.2 * math.tan(math.radians(35.0))), 50.0),
    "silhouette": (1.0, 1.0, 0.03, (0.0, -1.3 * math.sin(math.radians(80.0)), 1.3 * math.cos(math.radians(80.0))),
                   (0.0, 0.0, 0.0), 50.0),
}


def height_image(name="bumplab_plan_height", size=256):
    """The bricks-and-rivets height as a packed float image (packed, so saved files keep it)."""
    image = bpy.data.images.get(name)
    if image is None or tuple(image.size) != (size, size):
        if image is not None:
            bpy.data.images.remove(image)
        image = bpy.data.images.new(name, size, size, float_buffer=True, is_data=True)
        rgba = bricks_and_rivets(size, rows=4, bricks_per_row=2)[::-1, :, None].repeat(4, axis=2)
        rgba[..., 3] = 1.0
        image.pixels.foreach_set(rgba.ravel())
        image.update()
        image.pack()
    return image


def tile(name, size, repeats=1.0):
    """A one-quad square of `size` metres in the XY plane, its UVs spanning 0..`repeats`."""
    def build(bm):
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=size / 2.0, calc_uvs=True)
        layer = bm.loops.layers.uv.active
        for face in bm.faces:
            for loop in face.loops:
                loop[layer].uv = loop[layer].uv * repeats
    return mesh_from_bmesh(name, build)


def height_material(name, image, scale):
    """A Principled material with BumpLab's bump setup: what makes an object one the planner plans."""
    material = compat.new_node_material(name)
    material_setup.build_bump(material, image, scale, "UVMap")
    return material


def add_height_object(scene, name, mesh, *, scale=None, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0)):
    """An object of `mesh` with its own height material (the scene's height image, `scale` or the scene's)."""
    settings = scene.bumplab
    obj = bpy.data.objects.new(name, mesh)
    obj.data.materials.append(height_material(name, settings.height_image,
                                              settings.height_scale if scale is None else scale))
    obj.location, obj.rotation_euler = location, rotation
    scene.collection.objects.link(obj)
    return obj


def add_camera(scene, name, location, target, lens=50.0):
    camera = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    camera.location = location
    camera.data.lens = lens
    look_at(camera, Vector(target))
    scene.collection.objects.link(camera)
    scene.camera = scene.camera or camera
    return camera


def build(kind, scene=None):
    """(scene, object, camera) of one of SCENES: into `scene` if given, else into the scene
    "BumpLab Plan <kind>" (rebuilt if present)."""
    size, repeats, scale, location, target, lens = SCENES[kind]
    name = f"BumpLab Plan {kind}"
    if scene is None:
        remove_scene(name)
        scene = bpy.data.scenes.new(name)
    scene.render.resolution_x, scene.render.resolution_y = RESOLUTION
    scene.render.resolution_percentage = 100
    scene.bumplab.height_image = height_image()
    scene.bumplab.height_scale = scale
    obj = add_height_object(scene, name, tile(name, size, repeats))
    camera = add_camera(scene, f"{name} camera", location, target, lens)
    return scene, obj, camera

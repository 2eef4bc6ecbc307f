"""The self-shadow scene: the comparison's brick-and-rivet tile (1 m, one quad) under a low Sun lamp with hard
shadows, seen by orthographic cameras that frame the tile exactly (`comparison.shadows` measures POM's
self-shadowing on it against true displacement's own shadows).

Cameras: "top" looks straight down, so a pixel's centre sees the tile at u = (column + 0.5) / width,
v = 1 - (row + 0.5) / height whatever the relief (displacement is along the normal, and POM's march there ends
where it starts); "oblique" looks down at `OBLIQUE` degrees from the normal, where the march moves the hit too.
"""

import math

import bpy
from mathutils import Vector

from .. import compat
from .building import look_at
from .plan import height_image, tile

HEIGHT_SCALE = 0.03  # metres for a height value of 1, as the comparison's tile
SUN = (70.0, 0.5)  # degrees from the tile's normal, azimuth in radians from +X towards +Y
OBLIQUE = 45.0  # degrees from the normal


def sun_direction(angle_deg, azimuth):
    """The world direction towards a sun `angle_deg` from +Z at `azimuth` (radians from +X towards +Y)."""
    a = math.radians(angle_deg)
    return (math.sin(a) * math.cos(azimuth), math.sin(a) * math.sin(azimuth), math.cos(a))


def aim_sun(sun, angle_deg, azimuth):
    """Turn the lamp (it shines along its -Z) so that its +Z points `angle_deg` from the normal at `azimuth`."""
    sun.rotation_euler = (0.0, math.radians(angle_deg), azimuth)


def _camera(scene, name, angle_deg):
    camera = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = 1.0 if angle_deg == 0.0 else 1.2
    a = math.radians(angle_deg)
    camera.location = (0.0, -3.0 * math.sin(a), 3.0 * math.cos(a))
    look_at(camera, Vector((0.0, 0.0, 0.0)))
    scene.collection.objects.link(camera)
    return camera


def build(scene, *, height_size=256, height_scale=HEIGHT_SCALE, sun=SUN):
    """The tile, its material, the sun and the cameras in `scene`; returns (tile, sun, {view: camera}, height
    image). Sets the scene's BumpLab height image and scale when BumpLab is registered."""
    obj = bpy.data.objects.new("BumpLab Shadow Tile", tile("BumpLab Shadow Tile", 1.0))
    scene.collection.objects.link(obj)
    material = compat.new_node_material("BumpLab Shadow Tile")
    obj.data.materials.append(material)
    lamp = bpy.data.objects.new("BumpLab Sun", bpy.data.lights.new("BumpLab Sun", 'SUN'))
    lamp.data.angle = 0.0  # a point-like sun: hard shadows, as the march's
    lamp.data.energy = 3.0
    aim_sun(lamp, *sun)
    scene.collection.objects.link(lamp)
    cameras = {"top": _camera(scene, "BumpLab Shadow top", 0.0),
               "oblique": _camera(scene, "BumpLab Shadow oblique", OBLIQUE)}
    scene.camera = cameras["top"]
    image = height_image("bumplab_shadow_height", height_size)
    if hasattr(scene, "bumplab"):
        scene.bumplab.height_image = image
        scene.bumplab.height_scale = height_scale
    return obj, lamp, cameras, image

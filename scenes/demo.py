"""The demo scene: a floor plane and a sphere sharing one brick-and-rivet height map, a camera and a sun.

Everything lives in its own scene named DEMO_SCENE, so building it never touches the artist's scenes;
building again replaces the previous demo scene.
"""

import math
import os

import bmesh
import bpy

from .. import compat
from ..blender import render
from ..errors import OutputError
from .building import look_at, mesh_from_bmesh, remove_scene

DEMO_SCENE = "BumpLab Demo"
HEIGHT_SCALE = 0.02  # metres for a height value of 1


def _floor_mesh():
    return mesh_from_bmesh("BumpLab Demo Floor", lambda bm: bmesh.ops.create_grid(
        bm, x_segments=1, y_segments=1, size=1.0, calc_uvs=True))


def _sphere_mesh():
    mesh = mesh_from_bmesh("BumpLab Demo Sphere", lambda bm: bmesh.ops.create_uvsphere(
        bm, u_segments=48, v_segments=24, radius=0.5, calc_uvs=True))
    mesh.shade_smooth()
    return mesh


def _bump_material(name, height_image, height_scale, uv_tiles):
    """Height image -> Bump (Distance = height scale, so heights are metres) -> Principled BSDF."""
    material = compat.new_node_material(name)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdf = nodes["Principled BSDF"]
    coords = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (uv_tiles, uv_tiles, 1.0)
    texture = nodes.new("ShaderNodeTexImage")
    texture.image = height_image
    texture.interpolation = 'Cubic'
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = height_scale
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.35, 0.33, 0.30, 1.0)  # mortar
    ramp.color_ramp.elements[0].position = 0.05
    ramp.color_ramp.elements[1].position = 0.3
    ramp.color_ramp.elements[1].color = (0.45, 0.12, 0.06, 1.0)  # brick
    links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], texture.inputs["Vector"])
    links.new(texture.outputs["Color"], bump.inputs["Height"])
    links.new(texture.outputs["Color"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    bsdf.inputs["Roughness"].default_value = 0.55
    for x, node in enumerate((coords, mapping, texture, bump)):
        node.location = (-900 + 220 * x, 0)
    ramp.location = (-460, 300)
    return material


def build(height_path, *, resolution=(480, 270), samples=16, height_scale=HEIGHT_SCALE):
    """Build (or rebuild) the demo scene around the height map at `height_path`; returns the scene."""
    from mathutils import Vector

    remove_scene(DEMO_SCENE)
    scene = bpy.data.scenes.new(DEMO_SCENE)
    height_image = bpy.data.images.load(str(height_path), check_existing=True)
    height_image.colorspace_settings.is_data = True

    floor = bpy.data.objects.new("BumpLab Demo Floor", _floor_mesh())
    floor.scale = (2.0, 2.0, 1.0)
    floor.data.materials.append(_bump_material("BumpLab Demo Floor", height_image, height_scale, 4.0))
    sphere = bpy.data.objects.new("BumpLab Demo Sphere", _sphere_mesh())
    sphere.location = (0.0, 0.0, 0.5)
    sphere.data.materials.append(_bump_material("BumpLab Demo Sphere", height_image, height_scale, 2.0))

    camera = bpy.data.objects.new("BumpLab Demo Camera", bpy.data.cameras.new("BumpLab Demo Camera"))
    camera.location = (2.2, -2.6, 1.5)
    look_at(camera, Vector((0.0, 0.0, 0.35)))
    sun = bpy.data.objects.new("BumpLab Demo Sun", bpy.data.lights.new("BumpLab Demo Sun", 'SUN'))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(60.0), 0.0, math.radians(-40.0))  # low sun: relief casts light and shade
    for obj in (floor, sphere, camera, sun):
        scene.collection.objects.link(obj)
    scene.camera = camera

    world = bpy.data.worlds.get(DEMO_SCENE) or bpy.data.worlds.new(DEMO_SCENE)
    world.color = (0.05, 0.06, 0.08)
    scene.world = world
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.seed = 0
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    if hasattr(scene, "bumplab"):  # BumpLab registered: the sidebar starts from the demo's data
        scene.bumplab.height_image = height_image
        scene.bumplab.height_scale = height_scale
    return scene


def write_height(path, map_size):
    """The demo's brick-and-rivet height map, `map_size` pixels square, as a float EXR at `path` (its folder
    made if missing); OutputError when it cannot be written."""
    from ..bake.heightfields import bricks_and_rivets
    from ..bake.images import ImageError, write_image

    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        write_image(path, bricks_and_rivets(map_size)[..., None], depth="float",
                    metadata={"generator": "bumplab.bake.heightfields.bricks_and_rivets"})
    except (OSError, ImageError) as exc:
        raise OutputError(f"Cannot write the demo height map: {exc}") from None
    return path


def render_still(scene, filepath):
    """Render the scene's camera with Cycles to `filepath` (PNG), Blender's log off stdout; returns the path."""
    render.render_still(scene, filepath)
    return filepath

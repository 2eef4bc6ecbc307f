"""Cycles renders as arrays (row 0 the top of the image): the passes the comparison's metrics need
(combined, alpha, shading normal and depth), the UV probe the planner measures with, and stills to a file.
Every render runs with Blender's log kept off stdout (`blender.stdout.quiet`).

Why probe renders and not render passes: the `bpy` 5.x module writes only the Combined pass to a
multilayer EXR (Normal and Depth are enabled but never appear; 4.5 writes them). So normal and depth come
from two extra renders in which every material temporarily emits its own shading normal (whatever feeds
its BSDF's Normal input: the Bump, Normal Map or parallax output, else the geometry normal) or the view
depth, with its displacement kept. Emission goes to float EXR untouched by lights or colour management.
The probe nodes are removed afterwards and the materials' active outputs restored.
"""

import os
import tempfile
import time
from contextlib import contextmanager

import bpy
import numpy as np

from .. import compat, interrupts
from . import stdout

PROBE_TAG = "bumplab_probe"
UV_OFFSET = 64.0  # added to probed UVs so that emission, clamped at 0, keeps negative ones


def configure_render(scene, *, samples, resolution, seed=0):
    """Cycles on the CPU at fixed samples and seed, transparent film, no denoising, float EXR output."""
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.render.film_transparent = True
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'IMAGE'
    settings.file_format = 'OPEN_EXR'
    settings.color_mode = 'RGBA'
    settings.color_depth = '32'


def render_still(scene, filepath):
    """Render the scene's camera to `filepath` in its output format; returns the seconds the render took.

    A Ctrl+C noted since the last render (`interrupts.deferred`) stops here, before Cycles starts."""
    interrupts.check()
    previous = scene.render.filepath
    try:
        scene.render.filepath = str(filepath)
        with stdout.quiet():
            started = time.perf_counter()
            bpy.ops.render.render(write_still=True, scene=scene.name)
            return time.perf_counter() - started
    finally:
        scene.render.filepath = previous


def _render_to_array(scene):
    from ..bake.images import read_image  # OpenImageIO loads only when a render is read back

    fd, path = tempfile.mkstemp(prefix="bumplab_render_", suffix=".exr")
    os.close(fd)
    try:
        seconds = render_still(scene, path)
        return read_image(path), seconds
    finally:
        if os.path.exists(path):
            os.unlink(path)


def _active_output(tree):
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.target in {'ALL', 'CYCLES'}]
    active = [n for n in outputs if n.is_active_output]
    return (active or outputs or [None])[0]


def _linked_source(socket):
    return socket.links[0].from_socket if socket.is_linked else None


def _scene_materials(scene):
    materials = set()
    for obj in scene.objects:
        if obj.type == 'MESH' and obj.visible_get():
            materials.update(slot.material for slot in obj.material_slots if slot.material is not None)
    return [m for m in materials if m.node_tree is not None]


def _add_probe(material, quantity):
    """An active output emitting `quantity` ('NORMAL', 'UV' or 'DEPTH'); returns what to restore."""
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    output = _active_output(tree)
    surface = _linked_source(output.inputs["Surface"]) if output else None
    displacement = _linked_source(output.inputs["Displacement"]) if output else None

    def new(kind):
        node = nodes.new(kind)
        node[PROBE_TAG] = True
        return node

    probe_output = new("ShaderNodeOutputMaterial")
    probe_output.target = 'ALL'
    emission = new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    if quantity == 'NORMAL':
        normal_input = surface.node.inputs.get("Normal") if surface is not None else None
        source = _linked_source(normal_input) if normal_input is not None else None
        if source is None:
            source = new("ShaderNodeNewGeometry").outputs["Normal"]
        encode = new("ShaderNodeVectorMath")  # emission colours are clamped at 0: store n * 0.5 + 0.5
        encode.operation = 'MULTIPLY_ADD'
        encode.inputs[1].default_value = (0.5, 0.5, 0.5)
        encode.inputs[2].default_value = (0.5, 0.5, 0.5)
        links.new(source, encode.inputs[0])
        links.new(encode.outputs["Vector"], emission.inputs["Color"])
    elif quantity == 'UV':
        # The UV every texture reads: parallax's shifted UV where BumpLab set one up, else the UV map itself.
        reader = nodes.get("bumplab_normal_map")
        source = _linked_source(reader.inputs["Vector"]) if reader is not None else None
        if source is None:
            source = new("ShaderNodeUVMap").outputs["UV"]
        encode = new("ShaderNodeVectorMath")  # clamped at 0 too: shift by UV_OFFSET
        encode.operation = 'ADD'
        encode.inputs[1].default_value = (UV_OFFSET, UV_OFFSET, 0.0)
        links.new(source, encode.inputs[0])
        links.new(encode.outputs["Vector"], emission.inputs["Color"])
    else:
        camera_data = new("ShaderNodeCameraData")
        links.new(camera_data.outputs["View Z Depth"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], probe_output.inputs["Surface"])
    if displacement is not None:
        links.new(displacement, probe_output.inputs["Displacement"])
    was_active = [n for n in nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output
                  and not n.get(PROBE_TAG)]
    probe_output.is_active_output = True
    return was_active


def _remove_probes(material, was_active):
    nodes = material.node_tree.nodes
    for node in [n for n in nodes if n.get(PROBE_TAG)]:
        nodes.remove(node)
    for node in was_active:
        node.is_active_output = True


@contextmanager
def _probing(scene, quantity):
    # Meshes without any material get a stand-in for the probe, so they are measured too.
    bare = [o.data for o in scene.objects if o.type == 'MESH' and len(o.data.materials) == 0]
    stand_in = None
    if bare:
        stand_in = compat.new_node_material(PROBE_TAG)
        for mesh in bare:
            mesh.materials.append(stand_in)
    materials = _scene_materials(scene)
    restore = {m.name: _add_probe(m, quantity) for m in materials}
    view = scene.view_settings
    saved_view = (view.view_transform, view.look, view.exposure, view.gamma)
    view.view_transform, view.look, view.exposure, view.gamma = 'Standard', 'None', 0.0, 1.0
    try:
        yield
    finally:
        view.view_transform, view.look, view.exposure, view.gamma = saved_view
        for material in materials:
            _remove_probes(material, restore[material.name])
        if stand_in is not None:
            for mesh in bare:
                mesh.materials.pop()
            bpy.data.materials.remove(stand_in)


def render_passes(scene, camera=None):
    """Render `scene` (configured by `configure_render`) from `camera` (default: the scene camera).

    Returns (passes, seconds of the combined render). passes: "combined" (H, W, 4) linear, "alpha" (H, W),
    "normal" (H, W, 3) world-space shading normals (unit where alpha > 0), "depth" (H, W) metres along the
    view axis, divided by coverage so edge pixels are not pulled towards the background.
    """
    previous_camera = scene.camera
    if camera is not None:
        scene.camera = camera
    try:
        combined, seconds = _render_to_array(scene)
        with _probing(scene, 'NORMAL'):
            normal_rgba, _ = _render_to_array(scene)
        with _probing(scene, 'DEPTH'):
            depth_rgba, _ = _render_to_array(scene)
    finally:
        scene.camera = previous_camera
    alpha = combined[..., 3].copy()
    coverage = np.maximum(normal_rgba[..., 3:4], 1e-6)
    # Transparent film premultiplies: undo it, then decode n * 0.5 + 0.5.
    normal = normal_rgba[..., :3] / coverage * 2.0 - 1.0
    length = np.linalg.norm(normal, axis=-1, keepdims=True)
    normal = np.where(length > 1e-6, normal / np.maximum(length, 1e-6), 0.0).astype(np.float32)
    depth = (depth_rgba[..., 0] / coverage[..., 0]).astype(np.float32)
    return {"combined": combined, "alpha": alpha, "normal": normal, "depth": depth}, seconds


def render_uv(scene, camera=None):
    """One probe render of the UV each pixel's textures read (the planner's texture-shift measurement).

    Returns ((H, W, 2) UV, (H, W) alpha, seconds); UVs are divided by coverage like the normal pass."""
    previous_camera = scene.camera
    if camera is not None:
        scene.camera = camera
    try:
        with _probing(scene, 'UV'):
            rgba, seconds = _render_to_array(scene)
    finally:
        scene.camera = previous_camera
    alpha = rgba[..., 3].copy()
    uv = rgba[..., :2] / np.maximum(alpha, 1e-6)[..., None] - UV_OFFSET
    return uv.astype(np.float64), alpha, seconds

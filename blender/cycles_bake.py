"""Cycles bakes as arrays: the Cycles backend of *Bake Normal Map* (a Bump-node material's tangent-space
normals), and the shading normals an object's own materials give (`bake_shading_normals`, the oracle of the
conversions between tangent and object space and of the deformation comparison).

Contract: ``bake_tangent_normals(obj, height, scale, ...)`` takes a ``(H, W)`` float height
(row 0 the top, as in ``bake/``), builds a temporary material

    UV Map → Image Texture (the height, Non-Color, float) → Math × scale → Bump
    (Distance 1, so the height is in metres) → Diffuse BSDF Normal → Output

puts it in every material slot of ``obj``, bakes NORMAL in TANGENT space (OpenGL: +X,
+Y, +Z) with Cycles on the CPU into a float image, and returns ``(H, W, 3)`` float32
normals decoded to [-1, 1], row 0 the top. Green is negated for DirectX.

Non-destructive: the object's slots (and their links), the render engine and every bake
and sampling setting it touches are restored, and the temporary material and images are
removed, also when the bake fails (``CyclesBakeError``).

The texel size is not an input: Cycles measures slopes on the real surface, which is
what makes this an oracle for the numpy path's texel size from UVs.

Measured (128², 1 sample, against ``height_to_normal`` central): Cubic interpolation
agrees to ~0.02° mean on a plane and ~0.006° on a cylinder; Linear to ~0.3° / ~0.08°
(the bump's small offsets see one side of the bilinear kink at texel centres); Closest
sees no slope at all. More samples jitter the sample position inside the texel and
agree worse (4 samples: ~0.1°). Hence Cubic and 1 sample by default.
"""

from contextlib import contextmanager

import bpy
import numpy as np

from .. import compat
from ..errors import CyclesBakeError, UVMapError
from .images import new_data_image, read_pixels, write_pixels
from .mesh import resolve_uv_map

TEMP_PREFIX = "BumpLab temp "


def _height_image(name, height):
    rows, cols = height.shape
    image = new_data_image(name, cols, rows)
    write_pixels(image, height)
    return image


def _material(name, height_image, scale, uv_map, interpolation, wrap, target_image):
    material = compat.new_node_material(name)
    tree = material.node_tree
    tree.nodes.clear()
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = height_image
    texture.interpolation = interpolation
    texture.extension = 'REPEAT' if wrap else 'EXTEND'
    multiply = tree.nodes.new("ShaderNodeMath")
    multiply.operation = 'MULTIPLY'
    multiply.inputs[1].default_value = float(scale)
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 1.0
    bump.inputs["Distance"].default_value = 1.0
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    links = tree.links
    links.new(uv.outputs["UV"], texture.inputs["Vector"])
    links.new(texture.outputs["Color"], multiply.inputs[0])
    links.new(multiply.outputs["Value"], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], diffuse.inputs["Normal"])
    links.new(diffuse.outputs["BSDF"], output.inputs["Surface"])
    # The bake writes into the active Image Texture node's image.
    target = tree.nodes.new("ShaderNodeTexImage")
    target.image = target_image
    tree.nodes.active = target
    return material


class _Saved:
    """Attribute values to put back afterwards: (owner, name, value)."""

    def __init__(self):
        self.items = []

    def set(self, owner, name, value):
        self.items.append((owner, name, getattr(owner, name)))
        setattr(owner, name, value)

    def restore(self):
        for owner, name, value in reversed(self.items):
            setattr(owner, name, value)


@contextmanager
def _baking(obj, context, settings):
    """`obj` alone selected and active, the scene's engine and bake `settings` ({name: value} on
    scene.render.bake) set for Cycles on the CPU; all put back afterwards. Yields the bake's context override."""
    scene = context.scene
    view_layer = context.view_layer
    saved = _Saved()
    selection = [(o, o.select_get()) for o in view_layer.objects]
    active = view_layer.objects.active
    try:
        saved.set(scene.render, "engine", 'CYCLES')
        saved.set(scene.cycles, "device", 'CPU')
        saved.set(scene.cycles, "samples", int(settings.pop("samples", 1)))
        for name, value in settings.items():
            saved.set(scene.render.bake, name, value)
        for o, _ in selection:
            o.select_set(o == obj)
        view_layer.objects.active = obj
        view_layer.update()  # objects added since the last depsgraph evaluation are invisible to the bake
        # The bake reads the selection from the context, which headless Blender does not refresh.
        yield {"active_object": obj, "object": obj, "selected_objects": [obj], "selected_editable_objects": [obj]}
    finally:
        saved.restore()
        for o, was_selected in selection:
            o.select_set(was_selected)
        view_layer.objects.active = active


def _bake(context, override, **kwargs):
    try:
        with context.temp_override(**override):
            result = bpy.ops.object.bake(**kwargs)
    except RuntimeError as exc:
        raise CyclesBakeError(f"Cycles bake failed: {str(exc).strip()}") from None
    if result != {'FINISHED'}:
        raise CyclesBakeError(f"Cycles bake did not finish ({', '.join(sorted(result))})")


def _uv_map(mesh, uv_map):
    try:
        return resolve_uv_map(mesh, uv_map or "")
    except UVMapError as error:
        raise CyclesBakeError(str(error)) from None


def _check_cycles(obj, context):
    if obj is None or obj.type != 'MESH':
        raise CyclesBakeError("the Cycles backend needs a mesh object")
    if not hasattr(context.scene, "cycles"):
        raise CyclesBakeError("Cycles is not available in this Blender")


def bake_tangent_normals(obj, height, scale, *, wrap=True, convention="OPENGL", uv_map=None,
                         samples=1, interpolation="Cubic", context=None):
    """Cycles tangent-space normals of the Bump-node material on ``obj``; see the module docstring."""
    context = context or bpy.context
    _check_cycles(obj, context)
    mesh = obj.data
    uv_map = _uv_map(mesh, uv_map)
    height = np.asarray(height, dtype=np.float32)
    if height.ndim != 2 or 0 in height.shape:
        raise CyclesBakeError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.isfinite(height).all():
        raise CyclesBakeError("height contains NaN or infinity")
    rows, cols = height.shape

    height_image = target_image = material = None
    slots = [(slot.link, slot.material) for slot in obj.material_slots]
    added_slot = False
    settings = {"samples": samples, "normal_space": 'TANGENT', "normal_r": 'POS_X', "normal_g": 'POS_Y',
                "normal_b": 'POS_Z', "margin": 0, "use_selected_to_active": False, "target": 'IMAGE_TEXTURES',
                "use_clear": True}
    try:
        height_image = _height_image(TEMP_PREFIX + "height", height)
        target_image = new_data_image(TEMP_PREFIX + "normal", cols, rows)
        material = _material(TEMP_PREFIX + "bump", height_image, scale, uv_map, interpolation, wrap,
                             target_image)
        if not obj.material_slots:
            mesh.materials.append(material)
            added_slot = True
        for slot in obj.material_slots:
            slot.material = material
        with _baking(obj, context, settings) as override:
            _bake(context, override, type='NORMAL', normal_space='TANGENT', margin=0, uv_layer=uv_map,
                  use_selected_to_active=False, target='IMAGE_TEXTURES')

        normals = read_pixels(target_image)[..., :3] * 2.0 - 1.0
        if str(convention).upper() == "DIRECTX":
            normals[..., 1] *= -1.0
        return np.ascontiguousarray(normals, dtype=np.float32)
    finally:
        if added_slot:
            # pop() would leave an empty slot on the object; the mesh had no materials before.
            mesh.materials.clear()
        else:
            for slot, (link, original) in zip(obj.material_slots, slots):
                slot.link = link
                slot.material = original
        if material is not None:
            bpy.data.materials.remove(material)
        for image in (height_image, target_image):
            if image is not None:
                bpy.data.images.remove(image)


# Blender's bake writes n / 2 + 0.5 + 1e-5 (normal_compress: the bias rounds a flat map to 128 in 8 bits).
COMPRESS_BIAS = 1e-5


def bake_shading_normals(obj, shape, *, normal_space='OBJECT', uv_map=None, samples=1, context=None):
    """((H, W, 3) float32 normals, (H, W) bool baked) of the shading normal `obj`'s own materials give (whatever
    feeds their BSDFs' Normal), baked by Cycles in `normal_space` ('OBJECT', 'TANGENT' or 'WORLD') on the mesh
    as its modifiers make it, at `shape` = (rows, cols), row 0 the top. Texels no face covers are not baked.

    Each material gets a temporary image node (the bake writes into the active one), removed afterwards with the
    image; the materials are otherwise the object's own. CyclesBakeError for an object without materials."""
    context = context or bpy.context
    _check_cycles(obj, context)
    uv_map = _uv_map(obj.data, uv_map)
    materials = {slot.material for slot in obj.material_slots if slot.material is not None}
    if not materials or any(m.node_tree is None for m in materials):
        raise CyclesBakeError(f"object '{obj.name}' needs node materials to bake their shading normals")
    rows, cols = shape
    target = new_data_image(TEMP_PREFIX + "shading normal", cols, rows)
    write_pixels(target, np.zeros((rows, cols, 3), np.float32))  # unbaked: decodes to length sqrt(3)
    added = []
    settings = {"samples": samples, "normal_space": normal_space, "normal_r": 'POS_X', "normal_g": 'POS_Y',
                "normal_b": 'POS_Z', "margin": 0, "use_selected_to_active": False, "target": 'IMAGE_TEXTURES',
                "use_clear": False}
    try:
        for material in materials:
            tree = material.node_tree
            node = tree.nodes.new("ShaderNodeTexImage")
            node.image = target
            added.append((tree, node, tree.nodes.active))
            tree.nodes.active = node
        with _baking(obj, context, settings) as override:
            _bake(context, override, type='NORMAL', normal_space=normal_space, margin=0, uv_layer=uv_map,
                  use_selected_to_active=False, target='IMAGE_TEXTURES', use_clear=False)
        normals = (read_pixels(target)[..., :3] - np.float32(COMPRESS_BIAS)) * 2.0 - 1.0
    finally:
        for tree, node, active in added:
            tree.nodes.remove(node)
            tree.nodes.active = active
        bpy.data.images.remove(target)
    baked = np.abs(np.linalg.norm(normals, axis=2) - 1.0) < 1e-3
    return np.ascontiguousarray(normals, dtype=np.float32), baked

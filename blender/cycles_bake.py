"""The Cycles backend: bake a Bump-node material's tangent-space normals on an object.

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


def bake_tangent_normals(obj, height, scale, *, wrap=True, convention="OPENGL", uv_map=None,
                         samples=1, interpolation="Cubic", context=None):
    """Cycles tangent-space normals of the Bump-node material on ``obj``; see the module docstring."""
    context = context or bpy.context
    if obj is None or obj.type != 'MESH':
        raise CyclesBakeError("the Cycles backend needs a mesh object")
    mesh = obj.data
    try:
        uv_map = resolve_uv_map(mesh, uv_map or "")
    except UVMapError as error:
        raise CyclesBakeError(str(error)) from None
    if not hasattr(context.scene, "cycles"):
        raise CyclesBakeError("Cycles is not available in this Blender")
    height = np.asarray(height, dtype=np.float32)
    if height.ndim != 2 or 0 in height.shape:
        raise CyclesBakeError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.isfinite(height).all():
        raise CyclesBakeError("height contains NaN or infinity")
    rows, cols = height.shape

    scene = context.scene
    view_layer = context.view_layer
    height_image = target_image = material = None
    saved = _Saved()
    slots = [(slot.link, slot.material) for slot in obj.material_slots]
    added_slot = False
    selection = [(o, o.select_get()) for o in view_layer.objects]
    active = view_layer.objects.active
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

        saved.set(scene.render, "engine", 'CYCLES')
        saved.set(scene.cycles, "device", 'CPU')
        saved.set(scene.cycles, "samples", int(samples))
        saved.set(scene.render.bake, "normal_space", 'TANGENT')
        saved.set(scene.render.bake, "normal_r", 'POS_X')
        saved.set(scene.render.bake, "normal_g", 'POS_Y')
        saved.set(scene.render.bake, "normal_b", 'POS_Z')
        saved.set(scene.render.bake, "margin", 0)
        saved.set(scene.render.bake, "use_selected_to_active", False)
        saved.set(scene.render.bake, "target", 'IMAGE_TEXTURES')
        saved.set(scene.render.bake, "use_clear", True)

        for o, _ in selection:
            o.select_set(o == obj)
        view_layer.objects.active = obj
        view_layer.update()  # objects added since the last depsgraph evaluation are invisible to the bake
        # The bake reads the selection from the context, which headless Blender does not refresh.
        override = {"active_object": obj, "object": obj, "selected_objects": [obj],
                    "selected_editable_objects": [obj]}
        try:
            with context.temp_override(**override):
                result = bpy.ops.object.bake(type='NORMAL', normal_space='TANGENT', margin=0, uv_layer=uv_map,
                                             use_selected_to_active=False, target='IMAGE_TEXTURES')
        except RuntimeError as exc:
            raise CyclesBakeError(f"Cycles bake failed: {str(exc).strip()}") from None
        if result != {'FINISHED'}:
            raise CyclesBakeError(f"Cycles bake did not finish ({', '.join(sorted(result))})")

        normals = read_pixels(target_image)[..., :3] * 2.0 - 1.0
        if str(convention).upper() == "DIRECTX":
            normals[..., 1] *= -1.0
        return np.ascontiguousarray(normals, dtype=np.float32)
    finally:
        saved.restore()
        if added_slot:
            # pop() would leave an empty slot on the object; the mesh had no materials before.
            mesh.materials.clear()
        else:
            for slot, (link, original) in zip(obj.material_slots, slots):
                slot.link = link
                slot.material = original
        for o, was_selected in selection:
            o.select_set(was_selected)
        view_layer.objects.active = active
        if material is not None:
            bpy.data.materials.remove(material)
        for image in (height_image, target_image):
            if image is not None:
                bpy.data.images.remove(image)

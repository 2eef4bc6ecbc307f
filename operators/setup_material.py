"""Set up (and clear) one of BumpLab's five techniques on the active and selected meshes.

Everything is validated before anything changes: one object that cannot take the setup cancels the whole call
with an error naming it. Re-running clears BumpLab's previous setup first, so it is idempotent.
"""

import json
import math
import zlib

import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from .. import compat
from ..choices import DISPLACEMENT_MODE_ITEMS, TECHNIQUE_ITEMS
from ..shading import material_setup
from ..shading.material_setup import SetupError
from ..shading.nodes import MARK, PREFIX
from .tangents import TangentError, tangent_key, tangents_current, tangents_for_mesh, write_tangent_attributes

SUBDIVISION = PREFIX + "subdivision"
DISPLACE = PREFIX + "displace"
ADAPTIVE_KEY = "bumplab_adaptive_was"  # 4.x: the object's own adaptive-subdivision flag before BumpLab set it
FEATURE_SET_KEY = "bumplab_feature_set_was"  # 4.x: the scene's Cycles feature set before adaptive subdivision
BAKE_KEY = "bumplab_bake"
AUTO_LEVEL_MAX = 6  # auto subdivision stops here: each level quadruples the faces
baked = {"images": 0}  # normal maps baked in this process; planning reports it, tests count it


# -- mesh measurements -------------------------------------------------------------------------------------------

def resolve_uv_map(mesh, uv_map=""):
    """The UV layer name to use: `uv_map` if given, else the active render UV map; SetupError when missing."""
    if not mesh.uv_layers:
        raise SetupError(f"mesh '{mesh.name}' has no UV map")
    if uv_map:
        if uv_map not in mesh.uv_layers:
            raise SetupError(f"mesh '{mesh.name}' has no UV map '{uv_map}'")
        return uv_map
    return next((layer.name for layer in mesh.uv_layers if layer.active_render), mesh.uv_layers[0].name)


def _world_triangles(obj, uv_map):
    """(T, 3, 3) world-space corners and (T, 3, 2) UVs of the mesh's loop triangles."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", tris)
    corner_verts = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    positions = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", positions)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    world = positions.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
    uvs = np.empty(len(mesh.loops) * 2, dtype=np.float64)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uvs)
    return world[corner_verts[tris]].reshape(-1, 3, 3), uvs.reshape(-1, 2)[tris].reshape(-1, 3, 2)


def texel_density(obj, uv_map, resolution=(1, 1)):
    """bake.texel_density on the object's UV layout; SetupError when the layout gives no texel size."""
    from ..bake.texel_density import TexelDensityError, texel_size

    try:
        return texel_size(*_world_triangles(obj, uv_map), resolution)
    except TexelDensityError as error:
        raise SetupError(f"mesh '{obj.data.name}', UV map '{uv_map}': {error}") from None


def uv_per_metre(obj, uv_map):
    """(pu, pv): UV units per world metre along +u and +v (robust median over the faces)."""
    density = texel_density(obj, uv_map)
    return (1.0 / density.sx, 1.0 / density.sy)


def auto_subdivision_level(obj, image, uv_map):
    """Levels of Simple subdivision that bring the mean edge down to about one height texel."""
    mesh = obj.data
    if not len(mesh.edges):
        return 0
    edges = np.empty(len(mesh.edges) * 2, dtype=np.int64)
    mesh.edges.foreach_get("vertices", edges)
    positions = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", positions)
    matrix = np.array(obj.matrix_world, dtype=np.float64)[:3, :3]
    ends = (positions.reshape(-1, 3) @ matrix.T)[edges.reshape(-1, 2)]
    mean_edge = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1).mean()
    texel = min(texel_density(obj, uv_map, tuple(image.size)).texel_size)
    if not mean_edge > texel:
        return 0
    return int(min(AUTO_LEVEL_MAX, math.ceil(math.log2(mean_edge / texel))))


def image_height(image):
    """The image as a (H, W) float32 height with row 0 at the top (bake/ convention); luminance of RGB."""
    width, height = image.size
    channels = image.channels
    pixels = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, channels)[::-1]
    if channels >= 3:
        return np.ascontiguousarray(pixels[..., 0] * 0.2126 + pixels[..., 1] * 0.7152 + pixels[..., 2] * 0.0722)
    return np.ascontiguousarray(pixels[..., 0])


def object_scale(obj):
    """A uniform stand-in for the object's scale, so a Displace modifier (object space) moves metres."""
    det = abs(np.linalg.det(np.array(obj.matrix_world, dtype=np.float64)[:3, :3]))
    return det ** (1.0 / 3.0) if det > 0.0 else 1.0


# -- object side: modifiers and baked images -------------------------------------------------------------------

def clear_object(obj):
    """Remove BumpLab's modifiers from `obj` and restore its own adaptive-subdivision flag; True if any."""
    removed = False
    for modifier in [m for m in obj.modifiers if m.name.startswith(PREFIX)]:
        texture = getattr(modifier, "texture", None)
        obj.modifiers.remove(modifier)
        if texture is not None and texture.get(MARK) and texture.users == 0:
            bpy.data.textures.remove(texture)
        removed = True
    if ADAPTIVE_KEY in obj:
        compat.restore_object_adaptive_subdivision(obj, bool(obj[ADAPTIVE_KEY]))
        del obj[ADAPTIVE_KEY]
        removed = True
        _restore_feature_sets()
    return removed


def _restore_feature_sets():
    """4.x: put back the Cycles feature set adaptive subdivision switched to, once no object needs it."""
    if any(ADAPTIVE_KEY in obj for obj in bpy.data.objects):
        return
    for scene in bpy.data.scenes:
        if FEATURE_SET_KEY in scene:
            scene.cycles.feature_set = scene[FEATURE_SET_KEY]
            del scene[FEATURE_SET_KEY]


def _height_texture(image):
    name = f"{PREFIX}height {image.name}"
    texture = bpy.data.textures.get(name)
    if texture is None or texture.type != 'IMAGE':
        texture = bpy.data.textures.new(name, 'IMAGE')
        texture[MARK] = 1
    texture.image = image
    texture.extension = 'REPEAT'
    texture.use_interpolation = True
    return texture


def add_subdivision(obj, level, simple=True):
    modifier = obj.modifiers.new(SUBDIVISION, 'SUBSURF')
    modifier.subdivision_type = 'SIMPLE' if simple else 'CATMULL_CLARK'
    modifier.levels = modifier.render_levels = level
    return modifier


def add_displace(obj, image, scale, midlevel, uv_map):
    modifier = obj.modifiers.new(DISPLACE, 'DISPLACE')
    modifier.texture = _height_texture(image)
    modifier.texture_coords = 'UV'
    modifier.uv_layer = uv_map
    modifier.direction = 'NORMAL'
    modifier.mid_level = midlevel
    modifier.strength = scale / object_scale(obj)
    return modifier


def bake_normal_image(obj, material, image, scale, uv_map, filter_name, wrap):
    """The tangent-space normal map of `image` at this object's texel size, baked again only when stale.

    One map per material: materials on objects of different texel density need different maps."""
    from ..bake.normals import height_to_normal

    width, height = image.size
    texel_size = texel_density(obj, uv_map, (width, height)).texel_size
    heights = image_height(image)
    params = {"height": image.name, "crc": zlib.crc32(heights.tobytes()), "scale": float(scale),
              "texel_size": [round(t, 12) for t in texel_size], "filter": filter_name.lower(), "wrap": bool(wrap)}
    name = f"{PREFIX}normal {material.name}"
    normal_image = bpy.data.images.get(name)
    if normal_image is not None and normal_image.get(BAKE_KEY) == json.dumps(params, sort_keys=True) \
            and tuple(normal_image.size) == (width, height):
        return normal_image, False
    normals = height_to_normal(heights, texel_size=texel_size, scale=scale, filter=filter_name.lower(), wrap=wrap,
                               convention='OPENGL')
    if normal_image is None or tuple(normal_image.size) != (width, height):
        if normal_image is not None:
            bpy.data.images.remove(normal_image)
        normal_image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=True)
        normal_image[MARK] = 1
    if not normal_image.colorspace_settings.is_data:
        normal_image.colorspace_settings.is_data = True  # before the pixels: 5.x regenerates them on this change
    rgba = np.ones((height, width, 4), dtype=np.float32)
    rgba[..., :3] = normals[::-1] * 0.5 + 0.5  # Blender stores rows bottom-up
    normal_image.pixels.foreach_set(rgba.ravel())
    normal_image.update()
    normal_image.pack()  # a generated image is not saved with the file; packed, it is (as EXR)
    normal_image[BAKE_KEY] = json.dumps(params, sort_keys=True)
    baked["images"] += 1
    return normal_image, True


# -- validation and the setup itself ---------------------------------------------------------------------------

def target_objects(context):
    """The active object first, then the other selected ones; meshes only, each once."""
    objects = []
    active = context.view_layer.objects.active
    for obj in ([active] if active is not None else []) + list(context.selected_objects):
        if obj is not None and obj.type == 'MESH' and obj not in objects:
            objects.append(obj)
    return objects


def _needs_material(technique, displacement_mode):
    return not (technique == 'DISPLACEMENT' and displacement_mode == 'MODIFIER')


def validate(objects, technique, image, scale, uv_map, displacement_mode, steps=32, refine=5, warnings=None):
    """Every problem as SetupError before anything changes; returns [(object, material, uv map, tangents)]."""
    if image is None:
        raise SetupError("no height image: pick one in the BumpLab panel or pass height_image")
    if not (image.size[0] > 0 and image.size[1] > 0):
        raise SetupError(f"height image '{image.name}' has no pixels (is its file missing?)")
    if not math.isfinite(scale):
        raise SetupError(f"height scale must be finite, got {scale}")
    if not objects:
        raise SetupError("select at least one mesh object")
    limit = compat.max_shader_texture_reads()
    from ..bake.parallax import pom_texture_reads

    reads = pom_texture_reads(steps, refine)
    if technique == 'POM' and limit is not None and reads > limit:
        raise SetupError(f"POM with {steps} steps and {refine} refinements reads textures {reads} times; "
                         f"Cycles in this Blender runs out of shader stack above {limit} (use fewer steps)")
    plan = []
    for obj in objects:
        try:
            if obj.library is not None:
                raise SetupError("the object is linked from a library")
            name = resolve_uv_map(obj.data, uv_map)
            material = obj.active_material
            if _needs_material(technique, displacement_mode):
                material_setup.check_material(material, need_principled=technique in ('BUMP', 'NORMAL', 'PARALLAX',
                                                                                      'POM'))
            density = texel_density(obj, name)
            if density.warning and warnings is not None:
                warnings.append(f"object '{obj.name}': {density.warning}")
            tangents = None
            if technique in ('PARALLAX', 'POM') and not tangents_current(obj.data, name):
                # Computed now, written in apply(): a mesh MikkTSpace refuses must stop us before any change.
                # Tangents written for the same arrays and UV map are kept.
                tangents = (*tangents_for_mesh(obj.data, name), tangent_key(obj.data, name))
        except (SetupError, TangentError) as error:
            raise SetupError(f"object '{obj.name}': {error}") from None
        plan.append((obj, material, name, tangents))
    return plan


def apply(plan, technique, image, scale, *, steps=32, refine=5, subdivision=0, displacement_mode='MODIFIER',
          midlevel=0.0, filter_name="SOBEL", wrap=True):
    """Clear BumpLab's previous setup on each object and material of `plan`, then build `technique`."""
    done_materials = set()
    warnings = []
    if needs_data_colorspace(image):
        if image.source == 'GENERATED':
            # Changing a generated image's colour space regenerates (wipes) its pixels in 5.x.
            warnings.append(f"height image '{image.name}' is an unsaved 8-bit sRGB image; its heights are read "
                            "through the sRGB curve (save it and set it to Non-Color)")
        else:
            image.colorspace_settings.is_data = True  # heights are data; an sRGB curve would bend them
    for obj, material, uv_map, tangents in plan:
        clear_object(obj)
        if tangents is not None:
            write_tangent_attributes(obj.data, *tangents)
        if material is not None and material.name not in done_materials and material.library is None \
                and material.node_tree is not None:
            material_setup.clear(material)
        if technique == 'DISPLACEMENT':
            level = subdivision or auto_subdivision_level(obj, image, uv_map)
            if displacement_mode == 'MODIFIER':
                add_subdivision(obj, level)
                add_displace(obj, image, scale, midlevel, uv_map)
            else:
                modifier = add_subdivision(obj, level)
                if not compat.has_modifier_adaptive_subdivision():
                    obj[ADAPTIVE_KEY] = compat.adaptive_subdivision_enabled(obj, modifier)
                    scene = bpy.context.scene
                    if FEATURE_SET_KEY not in scene:
                        scene[FEATURE_SET_KEY] = scene.cycles.feature_set
                compat.enable_adaptive_subdivision(bpy.context.scene, obj, modifier)
        if material is None or material.name in done_materials or not _needs_material(technique, displacement_mode):
            continue
        done_materials.add(material.name)
        render_uv = resolve_uv_map(obj.data, "")
        if technique == 'BUMP':
            material_setup.build_bump(material, image, scale, uv_map, wrap)
        elif technique == 'NORMAL':
            normal_image, _ = bake_normal_image(obj, material, image, scale, uv_map, filter_name, wrap)
            material_setup.build_normal_map(material, normal_image, uv_map)
        elif technique in ('PARALLAX', 'POM'):
            normal_image, _ = bake_normal_image(obj, material, image, scale, uv_map, filter_name, wrap)
            material_setup.build_parallax(material, image, scale, uv_map, render_uv, uv_per_metre(obj, uv_map),
                                          technique, steps, refine, wrap, normal_image=normal_image)
        elif technique == 'DISPLACEMENT':
            material_setup.build_displacement(material, image, scale, midlevel, uv_map, wrap)
    return warnings


def needs_data_colorspace(image):
    """Byte images in a colour space other than Non-Color would have their heights bent by a transfer curve;
    float images are linear already."""
    return not image.is_float and not image.colorspace_settings.is_data


# -- operators ---------------------------------------------------------------------------------------------------

def _poll_objects(cls, context):
    if getattr(context.scene, "bumplab", None) is None:
        cls.poll_message_set("BumpLab's scene settings are not registered")
        return False
    if not target_objects(context):
        cls.poll_message_set("Select a mesh object")
        return False
    return True


class BUMPLAB_OT_setup_material(bpy.types.Operator):
    bl_idname = "bumplab.setup_material"
    bl_label = "Set Up Material"
    bl_description = ("Set up bump, normal, parallax, parallax occlusion or displacement from the height map on "
                      "the active and selected meshes, replacing only BumpLab's previous setup")
    bl_options = {'REGISTER', 'UNDO'}

    technique: EnumProperty(name="Technique", description="How the height map reaches the surface",
                            items=TECHNIQUE_ITEMS, default='BUMP')
    height_image: StringProperty(name="Height Image",
                                 description="Name of the height image; empty uses the scene's BumpLab height image")
    height_scale: FloatProperty(name="Height Scale", description="Metres for a height value of 1; unset uses the "
                                "scene's", default=0.02, unit='LENGTH', precision=4)
    uv_map: StringProperty(name="UV Map", description="UV map to use; empty uses the scene's, then the render UV map")
    steps: IntProperty(name="Steps", description="Parallax occlusion: linear ray-march steps", default=32, min=1,
                       max=256)
    refine: IntProperty(name="Refinements", description="Parallax occlusion: binary-search steps", default=5, min=0,
                        max=16)
    subdivision: IntProperty(name="Subdivision", description="Displacement: Simple subdivision levels; 0 = from the "
                             "texel size", default=0, min=0, max=8)
    displacement_mode: EnumProperty(name="Displacement", description="Where true displacement happens",
                                    items=DISPLACEMENT_MODE_ITEMS, default='MODIFIER')
    midlevel: FloatProperty(name="Midlevel", description="Displacement: the height value that stays on the surface",
                            default=0.0)

    @classmethod
    def poll(cls, context):
        return _poll_objects(cls, context)

    def _setting(self, name):
        """The operator's own value when the caller set it, else the scene's BumpLab setting."""
        if self.properties.is_property_set(name):
            return getattr(self, name)
        return getattr(bpy.context.scene.bumplab, name)

    def execute(self, context):
        settings = context.scene.bumplab
        technique = self._setting("technique")
        image = bpy.data.images.get(self.height_image) if self.height_image else settings.height_image
        if self.height_image and image is None:
            self.report({'ERROR'}, f"no image named '{self.height_image}'")
            return {'CANCELLED'}
        scale = self._setting("height_scale")
        mode = self._setting("displacement_mode")
        try:
            warnings = []
            plan = validate(target_objects(context), technique, image, scale, self._setting("uv_map"), mode,
                            self._setting("steps"), self._setting("refine"), warnings)
            warnings += apply(plan, technique, image, scale, steps=self._setting("steps"),
                              refine=self._setting("refine"), subdivision=self._setting("subdivision"),
                              displacement_mode=mode, midlevel=self._setting("midlevel"),
                              filter_name=settings.filter, wrap=settings.wrap)
        except SetupError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        for warning in warnings:
            self.report({'WARNING'}, warning)
        label = dict((item[0], item[1]) for item in TECHNIQUE_ITEMS)[technique]
        self.report({'INFO'}, f"{label} set up on {len(plan)} object(s)")
        return {'FINISHED'}


class BUMPLAB_OT_clear_material(bpy.types.Operator):
    bl_idname = "bumplab.clear_material"
    bl_label = "Clear BumpLab Setup"
    bl_description = ("Remove BumpLab's nodes and modifiers from the active and selected meshes and restore the "
                      "material's original wiring")
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return _poll_objects(cls, context)

    def execute(self, context):
        objects = target_objects(context)
        materials = {slot.material for obj in objects for slot in obj.material_slots if slot.material is not None}
        linked = sorted(m.name for m in materials if m.library is not None and material_setup.has_setup(m))
        if linked:
            self.report({'ERROR'}, f"material '{linked[0]}' is linked from a library; make it local first")
            return {'CANCELLED'}
        count = sum(material_setup.clear(m) for m in materials if m.node_tree is not None)
        count += sum(clear_object(obj) for obj in objects)
        self.report({'INFO'}, "Cleared BumpLab's setup" if count else "Nothing of BumpLab's to clear")
        return {'FINISHED'}


classes = (BUMPLAB_OT_setup_material, BUMPLAB_OT_clear_material)

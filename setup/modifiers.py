"""The object side of a setup: BumpLab's Subdivision and Displace modifiers, and Cycles adaptive subdivision.

Each modifier is named `bumplab_…`, so clearing finds exactly BumpLab's. On 4.x adaptive subdivision is a flag
on the object and the Experimental feature set on the scene; both are recorded before BumpLab changes them
and put back when the last object needing them is cleared.
"""

import math

import bpy

from .. import compat
from ..blender.mesh import object_mean_edge_length, object_scale
from ..blender.texel_density import texel_density
from ..shading.nodes import MARK, PREFIX

SUBDIVISION = PREFIX + "subdivision"
DISPLACE = PREFIX + "displace"
ADAPTIVE_KEY = "bumplab_adaptive_was"  # 4.x: the object's own adaptive-subdivision flag before BumpLab set it
FEATURE_SET_KEY = "bumplab_feature_set_was"  # 4.x: the scene's Cycles feature set before adaptive subdivision
AUTO_LEVEL_MAX = 6  # auto subdivision stops here: each level quadruples the faces


def has_modifiers(obj):
    return any(m.name.startswith(PREFIX) for m in obj.modifiers)


def auto_subdivision_level(obj, image, uv_map):
    """Levels of Simple subdivision that bring the mean edge down to about one height texel."""
    if not len(obj.data.edges):
        return 0
    mean_edge = object_mean_edge_length(obj)
    texel = min(texel_density(obj, uv_map, tuple(image.size)).texel_size)
    if not mean_edge > texel:
        return 0
    return int(min(AUTO_LEVEL_MAX, math.ceil(math.log2(mean_edge / texel))))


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


def add_adaptive_subdivision(scene, obj, level):
    """Subdivision for Cycles' adaptive (micropolygon) displacement, recording what 4.x changes on the object
    and the scene so `clear_object` can put it back."""
    modifier = add_subdivision(obj, level)
    if not compat.has_modifier_adaptive_subdivision():
        obj[ADAPTIVE_KEY] = compat.adaptive_subdivision_enabled(obj, modifier)
        if FEATURE_SET_KEY not in scene:
            scene[FEATURE_SET_KEY] = scene.cycles.feature_set
    compat.enable_adaptive_subdivision(scene, obj, modifier)
    return modifier

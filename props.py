"""Every BumpLab option declared once, as a bpy property factory: `option(key)`.

The scene settings (`properties.py`), the operators and the preferences declare each shared option through
`option(key)`, so name, description, default and range cannot drift apart between them. `SPECS` is plain
data: the keyword arguments of the bpy property, with its kind. A valid range here is the one the sidebar,
Python and headless calls all get; it can come from a pure-Python table of valid ranges (the core's bake
options) by updating `SPECS` at import, without touching the declarations that use it.

An operator option left unset takes the scene's BumpLab setting (`scene_value`), so the sidebar button and a
Python call with a few arguments both work.
"""

import bpy

from .choices import (BACKEND_ITEMS, CONVENTION_ITEMS, DEPTH_ITEMS, DISPLACEMENT_MODE_ITEMS, FILTER_ITEMS,
                      TECHNIQUE_ITEMS)
from .choices import NORMAL_SPACE_ITEMS

SPECS = {
    "height_scale": ("FloatProperty", dict(
        name="Height Scale",
        description="World height of a height value of 1, in metres; the same for bump, normal, parallax and "
                    "displacement",
        default=0.02, min=0.0, soft_max=1.0, unit='LENGTH', precision=4)),
    "height_image_name": ("StringProperty", dict(
        name="Height Image",
        description="Name of the image datablock holding the height; empty uses the scene's BumpLab height image",
        default="")),
    "uv_map": ("StringProperty", dict(
        name="UV Map",
        description="UV map for tangents, texel size and setups; empty uses each mesh's active render UV map",
        default="")),
    "filter": ("EnumProperty", dict(
        name="Filter", description="Derivative filter used to turn height into normals",
        items=FILTER_ITEMS, default='SOBEL')),
    "convention": ("EnumProperty", dict(
        name="Convention", description="Normal map green-channel convention",
        items=CONVENTION_ITEMS, default='OPENGL')),
    "depth": ("EnumProperty", dict(
        name="Depth", description="Bit depth and format of written normal maps",
        items=DEPTH_ITEMS, default='16')),
    "wrap": ("BoolProperty", dict(
        name="Tiling", description="Treat the height map as tiling; off clamps derivatives at the border",
        default=True)),
    "backend": ("EnumProperty", dict(
        name="Backend", description="How normal maps are baked",
        items=BACKEND_ITEMS, default='NUMPY')),
    "output_dir": ("StringProperty", dict(
        name="Output Folder",
        description="Where baked maps and reports go ('//' is the blend file's folder); empty uses the scene's "
                    "folder, then the add-on preference",
        subtype='DIR_PATH', default="")),
    "technique": ("EnumProperty", dict(
        name="Technique", description="How the height map reaches the surface",
        items=TECHNIQUE_ITEMS, default='BUMP')),
    "steps": ("IntProperty", dict(
        name="Steps",
        description="Parallax occlusion: linear ray-march steps (all are taken; shaders cannot stop early)",
        default=32, min=1, max=256)),
    "refine": ("IntProperty", dict(
        name="Refinements", description="Parallax occlusion: binary-search steps after the linear march",
        default=5, min=0, max=16)),
    "subdivision": ("IntProperty", dict(
        name="Subdivision",
        description="Displacement: Simple subdivision levels; 0 picks the level from the height map's texel size",
        default=0, min=0, max=8)),
    "displacement_mode": ("EnumProperty", dict(
        name="Displacement", description="Where true displacement happens",
        items=DISPLACEMENT_MODE_ITEMS, default='MODIFIER')),
    "midlevel": ("FloatProperty", dict(
        name="Midlevel", description="Displacement: the height value that stays on the surface",
        default=0.0, soft_min=0.0, soft_max=1.0)),
    "plan_budget": ("FloatProperty", dict(
        name="Budget",
        description="Plan: the largest error allowed, in pixels of parallax shift or silhouette displacement",
        default=0.5, min=0.01, soft_max=4.0, subtype='PIXEL')),
    "space": ("EnumProperty", dict(
        name="Map Space", description="Normal Map technique: the space of the map the setup reads (an object-space "
                                      "map is converted from the baked one for the mesh)",
        items=NORMAL_SPACE_ITEMS, default='TANGENT')),
    "shadow_light": ("StringProperty", dict(
        name="Shadow Light",
        description="Parallax occlusion: the Sun lamp (object name) the relief shadows itself from; empty: none",
        default="")),
    "shadow_steps": ("IntProperty", dict(
        name="Shadow Steps",
        description="Parallax occlusion: steps of the march from the hit towards the light (one height read each)",
        default=16, min=1, max=128)),
    "shadow_softness": ("FloatProperty", dict(
        name="Shadow Softness",
        description="Parallax occlusion: 0 gives hard shadows; above, a shadow fades in until the relief rises this "
                    "share of its height above the light's ray (Tatarchuk)",
        default=0.0, min=0.0, soft_max=1.0)),
    "convert_to": ("EnumProperty", dict(
        name="Convert To", description="The space to convert a normal map into",
        items=NORMAL_SPACE_ITEMS[::-1], default='OBJECT')),
    "padding": ("IntProperty", dict(
        name="Padding", description="Texels dilated out of every UV island (the rest outside is flat)",
        default=16, min=0, max=256)),
}


def option(key, **overrides):
    """The bpy property for option `key`. `overrides` are for what differs by nature, not by drift: the
    preference's default folder, a hidden deprecated alias."""
    kind, spec = SPECS[key]
    return getattr(bpy.props, kind)(**{**spec, **overrides})


def deprecated_alias(key, removed_in):
    """Option `key` under an old name, hidden from the UI; `deprecated_value` reads it and says so."""
    spec = SPECS[key][1]
    return option(key, name=f"{spec['name']} (deprecated)",
                  description=f"Deprecated name of {key} (removed in BumpLab {removed_in}): pass {key}",
                  options={'HIDDEN', 'SKIP_SAVE'})


def scene_value(operator, context, key):
    """The operator's own value of `key` when the caller set it, else the scene's BumpLab setting (else the
    operator's default, when the scene has no such setting)."""
    settings = getattr(context.scene, "bumplab", None)
    if operator.properties.is_property_set(key) or settings is None or not hasattr(settings, key):
        return getattr(operator, key)
    return getattr(settings, key)


def deprecated_value(operator, context, key, old_name, removed_in):
    """(value of `key`, warning or None), reading the deprecated `old_name` when only it was set."""
    if not operator.properties.is_property_set(old_name):
        return scene_value(operator, context, key), None
    if operator.properties.is_property_set(key):
        return getattr(operator, key), f"'{old_name}' is deprecated and ignored since '{key}' is set too " \
                                       f"(it goes in BumpLab {removed_in})"
    return getattr(operator, old_name), f"'{old_name}' is deprecated: pass '{key}' (it goes in BumpLab {removed_in})"

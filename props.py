"""Every BumpLab option declared once, as a bpy property factory: `option(key)`.

The scene settings (`properties.py`), the operators and the preferences declare each shared option through
`option(key)`, so name, description, default and range cannot drift apart between them. `SPECS` is plain
data: the keyword arguments of the bpy property, with its kind. A valid range here is the one the sidebar,
Python and headless calls all get; it can come from a pure-Python table of valid ranges (the core's bake
options) by updating `SPECS` and `RANGES` at import, without touching the declarations that use it.

Valid ranges: a bpy property clamps a value outside its hard `min`/`max` without a word (`steps=1000` became
256, `height_scale=-0.02` became 0), so no numeric option declares one. The sidebar's sliders keep a soft
range, and `RANGES` holds the rule of each numeric option, a `bake.options` declaration: the core's own for
the height scale and the texel size (the rule of `bumplab bake --scale` and of job files), the same kind of
declaration for the others. `check` (operators, for their arguments and the scene settings they read) and the
commands refuse a value outside it with `bake.options.OptionError`, whose message gives the range. One rule
per option, the same from the sidebar, Python and the command line. Infinity reaches `check` as 3.4e38, the
largest float a bpy property stores, and is refused as infinite.
"""

import math
import numbers

import bpy

from .choices import (BACKEND_ITEMS, CONVENTION_ITEMS, DEPTH_ITEMS, DISPLACEMENT_MODE_ITEMS, FILTER_ITEMS,
                      TECHNIQUE_ITEMS)
from .bake import options as bake_options
from .bake.options import Integer, Number, OptionError
from .choices import NORMAL_SPACE_ITEMS

SPECS = {
    "height_scale": ("FloatProperty", dict(
        name="Height Scale",
        description="World height of a height value of 1, in metres; the same for bump, normal, parallax and "
                    "displacement",
        default=0.02, soft_min=0.0, soft_max=1.0, unit='LENGTH', precision=4)),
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
        default=32, soft_min=1, soft_max=256)),
    "refine": ("IntProperty", dict(
        name="Refinements", description="Parallax occlusion: binary-search steps after the linear march",
        default=5, soft_min=0, soft_max=16)),
    "subdivision": ("IntProperty", dict(
        name="Subdivision",
        description="Displacement: Simple subdivision levels; 0 picks the level from the height map's texel size",
        default=0, soft_min=0, soft_max=8)),
    "displacement_mode": ("EnumProperty", dict(
        name="Displacement", description="Where true displacement happens",
        items=DISPLACEMENT_MODE_ITEMS, default='MODIFIER')),
    "midlevel": ("FloatProperty", dict(
        name="Midlevel", description="Displacement: the height value that stays on the surface",
        default=0.0, soft_min=0.0, soft_max=1.0)),
    "plan_budget": ("FloatProperty", dict(
        name="Budget",
        description="Plan: the largest error allowed, in pixels of parallax shift or silhouette displacement",
        default=0.5, soft_min=0.01, soft_max=4.0, subtype='PIXEL')),
    "texel_size": ("FloatVectorProperty", dict(
        name="Texel Size",
        description="World size of one texel along u and v in metres; 0 measures it on the active object's UVs",
        size=2, default=(0.0, 0.0), soft_min=0.0, soft_max=0.1, precision=6, unit='LENGTH')),
    "samples": ("IntProperty", dict(
        name="Samples", description="Cycles samples per pixel", default=16, soft_min=1, soft_max=256)),
    "resolution": ("IntProperty", dict(
        name="Width", description="Render width in pixels (height keeps the scene's aspect)",
        default=192, soft_min=16, soft_max=1024)),
    "map_size": ("IntProperty", dict(
        name="Map Size", description="Size in pixels of the generated square height map",
        default=1024, soft_min=16, soft_max=8192)),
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
        default=16, soft_min=1, soft_max=128)),
    "shadow_softness": ("FloatProperty", dict(
        name="Shadow Softness",
        description="Parallax occlusion: 0 gives hard shadows; above, a shadow fades in until the relief rises this "
                    "share of its height above the light's ray (Tatarchuk)",
        default=0.0, soft_min=0.0, soft_max=1.0)),
    "convert_to": ("EnumProperty", dict(
        name="Convert To", description="The space to convert a normal map into",
        items=NORMAL_SPACE_ITEMS[::-1], default='OBJECT')),
    "padding": ("IntProperty", dict(
        name="Padding", description="Texels dilated out of every UV island (the rest outside is flat)",
        default=16, soft_min=0, soft_max=256)),
}


def _rule(kind, key, minimum, maximum, **unit):
    """A `bake.options` declaration for option `key`, with its SPECS description and default."""
    spec = SPECS[key][1]
    return kind(key=key, flag=key, description=spec["description"], default=spec["default"], minimum=minimum,
                maximum=maximum, **unit)


# A budget under 0.01 px asks for more than a render resolves. The texel size's 0 (measured on the object's
# UVs) is the operator's own and is checked there.
RANGES = {
    "height_scale": bake_options.SCALE,
    "texel_size": bake_options.TEXEL_SIZE,
    "steps": _rule(Integer, "steps", 1, 256),
    "refine": _rule(Integer, "refine", 0, 16),
    "subdivision": _rule(Integer, "subdivision", 0, 8),
    "midlevel": _rule(Number, "midlevel", -1e6, 1e6),
    "plan_budget": _rule(Number, "plan_budget", 0.01, 1000.0, unit="px"),
    "samples": _rule(Integer, "samples", 1, 4096),
    "resolution": _rule(Integer, "resolution", 16, 4096),
    "map_size": _rule(Integer, "map_size", 16, 8192),
    "shadow_steps": _rule(Integer, "shadow_steps", 1, 128),
    "shadow_softness": _rule(Number, "shadow_softness", 0.0, 1.0),
    "padding": _rule(Integer, "padding", 0, 256),
}
_LARGEST_STORED = 3.4e38  # what a bpy float property makes of infinity


def check(key, value, label=None):
    """`value` (a number, or a sequence of them) when option `key` accepts it, else OptionError naming the
    option (`label`, by default its key) with the valid range."""
    rule = RANGES[key]
    try:
        for number in (value,) if isinstance(value, (str, numbers.Number)) else tuple(value):
            stored_infinity = isinstance(number, float) and abs(number) >= _LARGEST_STORED
            rule.check(math.copysign(math.inf, number) if stored_infinity else number)
    except OptionError as error:
        error.args = (error.describe(label or key),)
        raise
    return value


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

"""Set up (and clear) one of BumpLab's five techniques on mesh objects: the service every caller shares.

`validate` checks every object before anything changes and returns a `SetupPlan` (one `Target` per object,
with the tangents parallax needs already computed, so a mesh MikkTSpace refuses stops the call before any
change); `apply` clears BumpLab's previous setup on each target and builds the technique, and returns an
`Applied`: how many objects, normal-map bakes and tangent computations, and the warnings. Re-running
replaces only BumpLab's part, so it is idempotent; tangents and normal maps still current are kept.
"""

import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import compat
from ..bake.parallax import pom_texture_reads
from ..bake.tangents import TangentError
from ..blender.images import image_height
from ..blender.mesh import resolve_uv_map
from ..blender.tangents import tangent_key, tangents_current, tangents_for_mesh, write_tangent_attributes
from ..blender.texel_density import texel_density, uv_per_metre
from ..errors import SetupError
from ..shading import material_setup
from . import modifiers
from .normal_maps import material_normal_image
from .normal_spaces import object_space_image

TECHNIQUES = ("BUMP", "NORMAL", "PARALLAX", "POM", "DISPLACEMENT")


@dataclass(frozen=True)
class SetupOptions:
    """What a technique is built with besides the height image (the scene's BumpLab settings by default)."""
    height_scale: float = 0.02
    uv_map: str = ""  # empty: each mesh's active render UV map
    steps: int = 32
    refine: int = 5
    subdivision: int = 0  # 0: from the texel size
    displacement_mode: str = 'MODIFIER'
    midlevel: float = 0.0
    filter: str = 'SOBEL'
    wrap: bool = True
    space: str = 'TANGENT'  # NORMAL: the map's space, TANGENT or OBJECT (converted for the mesh)
    shadow_light: str = ""  # POM: the Sun lamp (object name) it self-shadows from; empty: no self-shadowing
    shadow_steps: int = 16  # POM: steps of the march towards the light
    shadow_softness: float = 0.0  # POM: 0 hard shadows; above, they fade in (bake.parallax.shadow_visibility)


def options_for(params, **settings):
    """SetupOptions for a parameter dict as the planner and the comparison write them (`steps`, `refine`,
    `subdivision`, each optional), the other options from `settings`."""
    return SetupOptions(steps=params.get("steps", 32), refine=params.get("refine", 5),
                        subdivision=params.get("subdivision", 0), **settings)


@dataclass
class Target:
    obj: object
    material: object  # the active material, or None (modifier displacement needs none)
    uv_map: str
    tangents: tuple = None  # (tangents, signs, key) computed by validate, written by apply; None: keep


@dataclass
class SetupPlan:
    technique: str
    image: object
    options: SetupOptions
    targets: list
    warnings: list = field(default_factory=list)  # found by validate (texel density)


@dataclass
class Applied:
    objects: int = 0
    bakes: int = 0  # normal maps baked or converted to object space (not the ones still current)
    tangents: int = 0  # meshes whose tangents were computed and written
    warnings: list = field(default_factory=list)


def needs_material(technique, displacement_mode):
    return not (technique == 'DISPLACEMENT' and displacement_mode == 'MODIFIER')


def needs_data_colorspace(image):
    """Byte images in a colour space other than Non-Color would have their heights bent by a transfer curve;
    float images are linear already."""
    return not image.is_float and not image.colorspace_settings.is_data


def check_heights_finite(image, heights=None):
    """SetupError naming `image` when any of its heights (`heights`, else read from it) is NaN or infinite:
    every technique would shade, bake or displace them into NaN."""
    heights = image_height(image) if heights is None else heights
    bad = int(np.count_nonzero(~np.isfinite(heights)))
    if bad:
        row, column = (int(i) for i in np.argwhere(~np.isfinite(heights))[0])
        raise SetupError(f"height image '{image.name}' has {bad} non-finite pixel(s) (NaN or infinity; the first "
                         f"at row {row}, column {column} from the top): fix or replace the image")


def validate(objects, technique, image, options, computing=None, heights_checked=False):
    """Every problem as SetupError before anything changes; returns the SetupPlan.

    `computing`: a set of (mesh pointer, UV map) whose tangents another plan of the same pass computes (the
    planner validates entry by entry); this plan adds its own and computes none of them again.
    `heights_checked`: the caller has already refused non-finite heights (`check_heights_finite`) in this pass."""
    if image is None:
        raise SetupError("no height image: pick one in the BumpLab panel or pass height_image")
    if not (image.size[0] > 0 and image.size[1] > 0):
        raise SetupError(f"height image '{image.name}' has no pixels (is its file missing?)")
    if not heights_checked:
        check_heights_finite(image)
    if not math.isfinite(options.height_scale):
        raise SetupError(f"height scale must be finite, got {options.height_scale}")
    if not objects:
        raise SetupError("select at least one mesh object")
    limit = compat.max_shader_texture_reads()
    shadow_steps = options.shadow_steps if technique == 'POM' and options.shadow_light else 0
    reads = pom_texture_reads(options.steps, options.refine, shadow_steps=shadow_steps)
    if technique == 'POM' and limit is not None and reads > limit:
        raise SetupError(f"POM with {options.steps} steps and {options.refine} refinements reads textures {reads} "
                         f"times; Cycles in this Blender runs out of shader stack above {limit} (use fewer steps)")
    _check_extras(technique, options)
    computing = set() if computing is None else computing
    plan = SetupPlan(technique, image, options, [])
    for obj in objects:
        try:
            if obj.library is not None:
                raise SetupError("the object is linked from a library")
            if obj.data.is_editmode:
                raise SetupError("its mesh is in Edit Mode; switch to Object Mode first")
            uv_map = resolve_uv_map(obj.data, options.uv_map)
            material = obj.active_material
            if needs_material(technique, options.displacement_mode):
                material_setup.check_material(material, need_principled=technique in ('BUMP', 'NORMAL', 'PARALLAX',
                                                                                      'POM'))
            density = texel_density(obj, uv_map)
            if density.warning:
                plan.warnings.append(f"object '{obj.name}': {density.warning}")
            tangents = None
            mesh_key = (obj.data.as_pointer(), uv_map)
            if technique in ('PARALLAX', 'POM') and mesh_key not in computing \
                    and not tangents_current(obj.data, uv_map):
                # Computed now, written in apply(): a mesh MikkTSpace refuses must stop us before any change.
                # Tangents written for the same arrays and UV map are kept.
                tangents = (*tangents_for_mesh(obj.data, uv_map), tangent_key(obj.data, uv_map))
                computing.add(mesh_key)
            if technique == 'NORMAL' and options.space == 'OBJECT':
                tangents_for_mesh(obj.data, uv_map)  # a mesh the conversion's MikkTSpace refuses stops us now
        except (SetupError, TangentError) as error:
            raise SetupError(f"object '{obj.name}': {error}") from None
        plan.targets.append(Target(obj, material, uv_map, tangents))
    if technique == 'NORMAL' and options.space == 'OBJECT':
        _check_one_mesh_per_material(plan.targets)
    return plan


def shadow_light(name):
    """The Sun lamp object named `name`; SetupError when there is none."""
    light = bpy.data.objects.get(name)
    if light is None or light.type != 'LIGHT' or light.data.type != 'SUN':
        kind = "no object" if light is None else f"a {light.type.lower()}" if light.type != 'LIGHT' else \
            f"a {light.data.type.lower()} lamp"
        raise SetupError(f"shadow light '{name}' is {kind}; self-shadowing follows a Sun lamp")
    return light


def _check_extras(technique, options):
    """The options of the object-space normal map and of self-shadowing."""
    if options.space not in ('TANGENT', 'OBJECT'):
        raise SetupError(f"normal map space must be TANGENT or OBJECT, got {options.space!r}")
    if technique == 'POM' and options.shadow_light:
        shadow_light(options.shadow_light)
        if int(options.shadow_steps) != options.shadow_steps or options.shadow_steps < 1:
            raise SetupError(f"shadow steps must be a whole number from 1 up, got {options.shadow_steps}")
        if not (math.isfinite(options.shadow_softness) and options.shadow_softness >= 0.0):
            raise SetupError(f"shadow softness must be a number >= 0, got {options.shadow_softness}")


def _check_one_mesh_per_material(targets):
    """An object-space map belongs to one mesh: a material shared by objects of different meshes cannot hold it."""
    meshes = {}
    for target in targets:
        if target.material is None:
            continue
        first = meshes.setdefault(target.material.name, target.obj)
        if first.data != target.obj.data:
            raise SetupError(f"material '{target.material.name}' is on '{first.name}' and '{target.obj.name}', "
                             "which have different meshes; an object-space normal map fits one mesh (give each "
                             "its own material)")


def _prepare_image(image):
    """Heights are data: a byte image gets the Non-Color space (an sRGB curve would bend them); returns a
    warning for an unsaved generated one, whose pixels that change would wipe."""
    if not needs_data_colorspace(image):
        return None
    if image.source == 'GENERATED':
        # Changing a generated image's colour space regenerates (wipes) its pixels in 5.x.
        return (f"height image '{image.name}' is an unsaved 8-bit sRGB image; its heights are read "
                "through the sRGB curve (save it and set it to Non-Color)")
    image.colorspace_settings.is_data = True
    return None


def apply(plan):
    """Clear BumpLab's previous setup on each target of `plan` (object and material), then build its
    technique. Returns what it did (Applied)."""
    technique, image, options = plan.technique, plan.image, plan.options
    scale = options.height_scale
    done = Applied(objects=len(plan.targets))
    warning = _prepare_image(image)
    if warning:
        done.warnings.append(warning)
    done_materials = set()
    for target in plan.targets:
        obj, material, uv_map = target.obj, target.material, target.uv_map
        modifiers.clear_object(obj)
        if target.tangents is not None:
            write_tangent_attributes(obj.data, *target.tangents)
            done.tangents += 1
        if material is not None and material.name not in done_materials and material.library is None \
                and material.node_tree is not None:
            material_setup.clear(material)
        if technique == 'DISPLACEMENT':
            level = options.subdivision or modifiers.auto_subdivision_level(obj, image, uv_map)
            if options.displacement_mode == 'MODIFIER':
                modifiers.add_subdivision(obj, level)
                modifiers.add_displace(obj, image, scale, options.midlevel, uv_map)
            else:
                modifiers.add_adaptive_subdivision(bpy.context.scene, obj, level)
        if material is None or material.name in done_materials \
                or not needs_material(technique, options.displacement_mode):
            continue
        done_materials.add(material.name)
        if technique == 'BUMP':
            material_setup.build_bump(material, image, scale, uv_map, options.wrap)
        elif technique == 'DISPLACEMENT':
            material_setup.build_displacement(material, image, scale, options.midlevel, uv_map, options.wrap)
        else:
            normal_image, baked = material_normal_image(obj, material, image, scale, uv_map, options.filter,
                                                        options.wrap)
            done.bakes += baked
            if technique == 'NORMAL':
                if options.space == 'OBJECT':
                    normal_image, converted = object_space_image(obj, material, normal_image, uv_map)
                    done.bakes += converted
                material_setup.build_normal_map(material, normal_image, uv_map, space=options.space)
            else:
                light = shadow_light(options.shadow_light) if technique == 'POM' and options.shadow_light else None
                material_setup.build_parallax(material, image, scale, uv_map, resolve_uv_map(obj.data, ""),
                                              uv_per_metre(obj, uv_map), technique, options.steps,
                                              options.refine, options.wrap, normal_image=normal_image,
                                              shadow_light=light, shadow_steps=options.shadow_steps,
                                              shadow_softness=options.shadow_softness)
    return done


def set_up(objects, technique, image, options):
    """validate, then apply: the operator's call. Returns Applied with validate's warnings first."""
    plan = validate(objects, technique, image, options)
    done = apply(plan)
    done.warnings[:0] = plan.warnings
    return done


def set_up_and_evaluate(scene, obj, technique, image, options):
    """One technique on `obj`, then its modifier stack evaluated, so a timing around it is the whole
    preparation (tangents, bakes, modifiers): the comparison's and the planner's measurements."""
    done = apply(validate([obj], technique, image, options))
    depsgraph = scene.view_layers[0].depsgraph
    depsgraph.update()
    obj.evaluated_get(depsgraph).data  # the modifier stack really runs here
    return done


def clear(objects):
    """Remove BumpLab's nodes and modifiers from `objects` and their materials, restoring the artist's wiring.
    Returns how many materials and objects had any; SetupError (nothing changed) when a material with a
    setup is linked from a library."""
    materials = {slot.material for obj in objects for slot in obj.material_slots if slot.material is not None}
    linked = sorted(m.name for m in materials if m.library is not None and material_setup.has_setup(m))
    if linked:
        raise SetupError(f"material '{linked[0]}' is linked from a library; make it local first")
    count = sum(material_setup.clear(m) for m in materials if m.node_tree is not None)
    return count + sum(modifiers.clear_object(obj) for obj in objects)

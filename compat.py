"""The API differences between the Blender versions BumpLab supports (4.2 LTS to 5.x).

Every version check lives here, so the rest of the code reads the same on all of them.
"""

import bpy


def blender_version() -> tuple:
    return tuple(bpy.app.version)


def eevee_engine_id() -> str:
    """The EEVEE render engine identifier: 'BLENDER_EEVEE_NEXT' in 4.2-4.5, 'BLENDER_EEVEE' from 5.0."""
    engines = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in engines else "BLENDER_EEVEE"


def has_modifier_adaptive_subdivision() -> bool:
    """5.0 moved Cycles adaptive subdivision from the object's Cycles settings onto the Subdivision modifier."""
    return "use_adaptive_subdivision" in bpy.types.SubsurfModifier.bl_rna.properties


def enable_adaptive_subdivision(scene, obj, subsurf_modifier) -> None:
    """Turn on Cycles adaptive (micropolygon) subdivision for one object.

    4.x needs the Experimental feature set and the per-object flag; 5.x has a flag on the modifier.
    """
    if has_modifier_adaptive_subdivision():
        subsurf_modifier.use_adaptive_subdivision = True
    else:
        scene.cycles.feature_set = 'EXPERIMENTAL'
        obj.cycles.use_adaptive_subdivision = True


def adaptive_subdivision_enabled(obj, subsurf_modifier) -> bool:
    if has_modifier_adaptive_subdivision():
        return bool(subsurf_modifier.use_adaptive_subdivision)
    return bool(obj.cycles.use_adaptive_subdivision)


def has_shader_repeat_zone() -> bool:
    """Shader-node Repeat Zones; none of the supported releases ship them yet (only geometry nodes do)."""
    return hasattr(bpy.types, "ShaderNodeRepeatInput")


def new_node_material(name):
    """A new material with its default node tree (Principled BSDF into Material Output).

    5.0 gives every new material its node tree and deprecates `use_nodes`; 4.x needs it switched on.
    """
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    return material


def restore_object_adaptive_subdivision(obj, enabled) -> None:
    """Put back the object's own adaptive-subdivision flag (4.x keeps it on the object; 5.x on the modifier,
    which goes away with the modifier, so there is nothing to restore)."""
    if not has_modifier_adaptive_subdivision():
        obj.cycles.use_adaptive_subdivision = bool(enabled)


def max_shader_texture_reads():
    """How many image-texture reads one unrolled shader chain may take before Cycles' SVM stack overflows.

    Measured with BumpLab's POM chain: 5.3's Cycles runs out of SVM stack above 80 reads (the material then
    renders black with "out of SVM stack space"); 4.5 and 5.0 render 261 reads (256 steps + 5) fine. None means
    no limit was found.
    """
    return 80 if blender_version() >= (5, 3, 0) else None


def normal_map_normalizes_interpolated_normal() -> bool:
    """Cycles' Normal Map node (tangent space) normalises the interpolated smooth normal before building the
    frame from 5.3 on; 4.5 and 5.0 use it unnormalised, as MikkTSpace's pixel recipe and Blender's tangent-space
    bake do (measured on a UV sphere at 128²: 0.003 degrees against Cycles with the rule, 0.10 without; versions
    between 5.0 and 5.3 are untested). In every version the node decodes with MikkTSpace computed on the render
    triangles (`bake.spaces.render_tangents`), not on the quads `Mesh.calc_tangents` uses."""
    return blender_version() >= (5, 3, 0)

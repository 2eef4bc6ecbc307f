"""The compatibility layer gives working answers on whichever Blender runs the suite."""


def test_eevee_engine_id_is_an_engine_this_blender_has(blender):
    from bumplab import compat

    scene = blender.context.scene
    scene.render.engine = compat.eevee_engine_id()
    assert scene.render.engine == compat.eevee_engine_id()
    assert (compat.eevee_engine_id() == "BLENDER_EEVEE_NEXT") == (compat.blender_version() < (5, 0, 0))


def test_adaptive_subdivision_switches_on_where_this_version_keeps_it(blender):
    from bumplab import compat

    bpy = blender
    obj = bpy.data.objects.new("Adaptive", bpy.data.meshes.new("Adaptive"))
    bpy.context.scene.collection.objects.link(obj)
    modifier = obj.modifiers.new("Subdivision", 'SUBSURF')
    assert not compat.adaptive_subdivision_enabled(obj, modifier)
    compat.enable_adaptive_subdivision(bpy.context.scene, obj, modifier)
    assert compat.adaptive_subdivision_enabled(obj, modifier)
    assert compat.has_modifier_adaptive_subdivision() == (compat.blender_version() >= (5, 0, 0))
    if not compat.has_modifier_adaptive_subdivision():
        assert bpy.context.scene.cycles.feature_set == 'EXPERIMENTAL'


def test_shader_repeat_zone_detection_matches_the_node_types(blender):
    from bumplab import compat

    bpy = blender
    tree = bpy.data.node_groups.new("Probe", "ShaderNodeTree")
    try:
        tree.nodes.new("ShaderNodeRepeatInput")
        exists = True
    except RuntimeError:
        exists = False
    assert compat.has_shader_repeat_zone() == exists


def test_new_node_material_has_the_default_tree_without_deprecation(blender, recwarn):
    from bumplab import compat

    material = compat.new_node_material("Compat Material")
    assert {n.bl_idname for n in material.node_tree.nodes} == {"ShaderNodeBsdfPrincipled", "ShaderNodeOutputMaterial"}
    assert not [w for w in recwarn if issubclass(w.category, DeprecationWarning)]


def test_restoring_the_object_adaptive_flag_undoes_enabling_it(blender):
    from bumplab import compat

    bpy = blender
    obj = bpy.data.objects.new("Adaptive Restore", bpy.data.meshes.new("Adaptive Restore"))
    bpy.context.scene.collection.objects.link(obj)
    modifier = obj.modifiers.new("Subdivision", 'SUBSURF')
    compat.enable_adaptive_subdivision(bpy.context.scene, obj, modifier)
    compat.restore_object_adaptive_subdivision(obj, False)
    # 5.x: the flag lives on the modifier, which BumpLab removes; the object-level restore must not touch it.
    assert compat.adaptive_subdivision_enabled(obj, modifier) == compat.has_modifier_adaptive_subdivision()

"""Registering and unregistering leaves Blender as it was, and can be repeated."""

import pytest


def _bumplab_leftovers(bpy):
    classes = sorted(name for name in dir(bpy.types) if name.startswith("BUMPLAB_"))
    scene_properties = [name for name in ("bumplab",) if hasattr(bpy.types.Scene, name)]
    handlers = sorted(
        f"{kind}:{getattr(fn, '__module__', '')}"
        for kind in dir(bpy.app.handlers) if not kind.startswith("_")
        for fn in (getattr(bpy.app.handlers, kind) if isinstance(getattr(bpy.app.handlers, kind), list) else [])
        if getattr(fn, "__module__", "").startswith("bumplab"))
    return classes, scene_properties, handlers


def test_register_unregister_register_again(blender):
    import bumplab
    from bumplab import cli_command

    bpy = blender
    assert _bumplab_leftovers(bpy) == ([], [], [])
    for _ in range(2):
        bumplab.register()
        classes, properties, _handlers = _bumplab_leftovers(bpy)
        assert "BUMPLAB_PT_view3d" in classes and "BUMPLAB_PT_shader" in classes
        assert properties == ["bumplab"]
        assert cli_command.is_registered()
        assert bpy.context.scene.bumplab.height_scale == pytest.approx(0.02)
        bumplab.unregister()
        assert _bumplab_leftovers(bpy) == ([], [], [])
        assert not cli_command.is_registered()


def test_every_operator_follows_the_naming_and_undo_conventions(addon):
    bpy = addon
    from bumplab import operators

    for cls in operators._classes():
        assert cls.__name__.startswith("BUMPLAB_OT_"), cls
        assert cls.bl_idname.startswith("bumplab."), cls
        assert cls.__name__ == "BUMPLAB_OT_" + cls.bl_idname.split(".", 1)[1], cls
        assert {'REGISTER', 'UNDO'} <= set(cls.bl_options), cls
        assert getattr(cls, "bl_description", ""), cls
        assert getattr(bpy.ops.bumplab, cls.bl_idname.split(".", 1)[1]).get_rna_type()


def test_preferences_use_the_package_name():
    import bumplab
    from bumplab.preferences import BUMPLAB_AddonPreferences

    assert BUMPLAB_AddonPreferences.bl_idname == bumplab.__name__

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


@pytest.mark.parametrize("script", [
    "bumplab.register()",
    # Neither a handler per registration nor one left after unregister: either would unregister twice at exit.
    "bumplab.register(); bumplab.unregister(); bumplab.register(); bumplab.unregister(); bumplab.register()",
    "bumplab.register(); bumplab.unregister()",
])
def test_a_script_that_registers_and_exits_without_unregistering_exits_0(script):
    # With the bpy module of 4.5 it ended in a segmentation fault (139): the registered CLI command; the
    # registered classes alone made it hang at exit.
    import subprocess
    import sys

    try:
        done = subprocess.run([sys.executable, "-c", f"import bumplab; {script}; print('done')"],
                              capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("the interpreter hung at exit")
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.splitlines()[-1] == "done"
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr[-2000:]


def test_bad_arguments_through_blenders_command_return_2(addon, capsys):
    # `blender -b --command bumplab bake --jobs x`: argparse's SystemExit must come back as the status.
    from bumplab import cli_command

    assert cli_command.execute(["bake", "--jobs", "x"]) == 2
    assert cli_command.execute(["bake", "h.png", "-o", "n.png", "--scale", "1e308"]) == 2
    assert cli_command.execute(["no-such-command"]) == 2
    assert cli_command.execute(["bake", "--help"]) == 0
    assert "--texel-size" in capsys.readouterr().out

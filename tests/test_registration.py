"""Registering and unregistering leaves Blender as it was, and can be repeated; every option is declared once."""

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


def _declared(rna):
    """What a property declaration says, as comparable values."""
    fields = {"name": rna.name, "description": rna.description, "type": rna.type}
    if rna.type in ('FLOAT', 'INT'):
        fields.update(unit=rna.unit, default=round(rna.default, 6), min=round(rna.hard_min, 6), max=rna.hard_max,
                      soft_min=round(rna.soft_min, 6), soft_max=round(rna.soft_max, 6))
    elif rna.type == 'ENUM':
        fields.update(default=rna.default, items=[(i.identifier, i.name, i.description) for i in rna.enum_items])
    else:
        fields.update(default=rna.default, subtype=rna.subtype)
    return fields


def test_every_shared_option_is_declared_alike_everywhere(addon):
    """Regression: height_scale, midlevel, steps and the filter were declared two or three times and had
    drifted (no minimum on the setup's height scale, different descriptions and ranges)."""
    bpy = addon
    from bumplab import operators, props

    declared = {}
    from bumplab.properties import BumpLabSettings

    owners = [(BumpLabSettings.__name__, BumpLabSettings.bl_rna)]
    owners += [(cls.__name__, getattr(bpy.ops.bumplab, cls.bl_idname.split(".", 1)[1]).get_rna_type())
               for cls in operators._classes()]
    for owner, owner_rna in owners:
        for rna in owner_rna.properties:
            key = {"budget_px": "plan_budget", "height_image": "height_image_name"}.get(rna.identifier,
                                                                                       rna.identifier)
            if key in props.SPECS and rna.type != 'POINTER':
                declared.setdefault(key, []).append((owner, _declared(rna)))
    assert set(declared) == set(props.SPECS)
    for key, uses in declared.items():
        first = uses[0][1]
        assert [owner for owner, fields in uses if fields != first] == [], key
    shared = {key for key, uses in declared.items() if len(uses) > 1}
    assert {"height_scale", "midlevel", "steps", "filter", "uv_map"} <= shared
    # The slider starts at 0; the valid range is the core's (bake.options.SCALE), checked by the service, because
    # a hard minimum silently turned height_scale=-0.02 into a flat map.
    assert _declared(bpy.ops.bumplab.setup_material.get_rna_type().properties["height_scale"])["soft_min"] == 0.0


def test_every_preference_is_read(addon, tmp_path):
    """Regression: Default Height Scale and Default Filter were shown and read by nothing; the one preference
    left is the folder BumpLab writes to when the scene names none."""
    bpy = addon
    from bumplab import preferences

    assert list(preferences.BUMPLAB_AddonPreferences.__annotations__) == ["output_dir"]
    original = preferences._Defaults.output_dir
    preferences._Defaults.output_dir = str(tmp_path)
    try:
        assert bpy.context.scene.bumplab.output_dir == ""
        assert preferences.output_folder() == str(tmp_path)
    finally:
        preferences._Defaults.output_dir = original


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

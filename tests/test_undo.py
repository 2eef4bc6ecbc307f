"""Ctrl+Z: what BumpLab's operators change is all undoable data, so one undo step restores the state before.

Headless bpy keeps an undo stack, but an operator called from Python pushes no step there (in Blender's UI the
REGISTER/UNDO flag makes the window manager push one after the operator). So each test pushes the step itself,
as the UI would, undoes it and compares, then runs the operator again: state kept outside Blender's data (a
cache holding IDs, say) would now be stale and fail. After an undo every ID pointer is stale, so everything is
looked up again by name.
"""

import pytest

from test_materials import TECHNIQUES, _object_snapshot, _setup, _snapshot
from test_materials import scene as artist_scene  # noqa: F401  (the fixture, used by `scene`)


@pytest.fixture
def scene(artist_scene):  # noqa: F811
    bpy, _, _ = artist_scene
    bpy.ops.ed.undo_push(message="artist's scene")
    return bpy


def _undo(bpy):
    bpy.ops.ed.undo_push(message="BumpLab")  # what the UI does after an UNDO operator
    bpy.ops.ed.undo()


def _state(bpy):
    obj = bpy.data.objects["Plane"]
    mesh = obj.data
    return (_snapshot(obj.active_material), _object_snapshot(obj),
            sorted(a.name for a in mesh.attributes if a.name.startswith("bumplab")),
            sorted(i.name for i in bpy.data.images), sorted(g.name for g in bpy.data.node_groups))


@pytest.mark.parametrize("technique, options", TECHNIQUES)
def test_undo_after_a_setup_restores_the_artists_scene(scene, technique, options):
    bpy = scene
    before = _state(bpy)
    assert _setup(bpy, technique=technique, **options) == {'FINISHED'}
    after = _state(bpy)
    assert after != before
    _undo(bpy)
    assert _state(bpy) == before
    assert _setup(bpy, technique=technique, **options) == {'FINISHED'}
    assert _state(bpy) == after


def test_undo_after_clear_brings_the_setup_back(scene):
    bpy = scene
    assert _setup(bpy, technique='POM', steps=4, refine=1) == {'FINISHED'}
    with_setup = _state(bpy)
    bpy.ops.ed.undo_push(message="setup")
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    cleared = _state(bpy)
    assert cleared != with_setup
    _undo(bpy)
    assert _state(bpy) == with_setup
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _state(bpy) == cleared


def test_undo_after_compute_tangents_removes_the_attributes(scene):
    bpy = scene
    before = _state(bpy)
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}
    assert "bumplab_tangent" in bpy.data.objects["Plane"].data.attributes
    _undo(bpy)
    assert _state(bpy) == before
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}


def test_every_operator_that_changes_data_is_undoable(addon):
    import bpy

    ops = [cls for cls in bpy.types.Operator.__subclasses__() if cls.__name__.startswith("BUMPLAB_OT_")]
    assert len(ops) >= 5
    for cls in ops:
        assert {'REGISTER', 'UNDO'} <= set(cls.bl_options), cls.__name__

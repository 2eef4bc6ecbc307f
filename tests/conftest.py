"""Shared fixtures. Pure-core tests use none of them and never import bpy."""

import pytest


@pytest.fixture
def blender():
    """bpy, reset to an empty factory scene."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy


@pytest.fixture
def addon(blender):
    """BumpLab registered on an empty factory scene, unregistered afterwards."""
    import bumplab

    bumplab.register()
    try:
        yield blender
    finally:
        bumplab.unregister()

"""Operators: thin. Each declares its properties (`props.option`), polls with a message, and its `execute`
calls a service (`setup/`, `planning/`, `comparison/`, `scenes/`), reporting a `BumpLabError` as an error.

Every module listed here has a `classes` tuple; they register in this order and unregister in reverse.
"""

import importlib

import bpy

MODULES = (
    "demo_scene",
    "compute_tangents",
    "bake_normal_map",
    "setup_material",
    "compare",
    "plan_effects",
    "convert_normal_map",
)


def _classes():
    classes = []
    for name in MODULES:
        classes.extend(importlib.import_module(f".{name}", __package__).classes)
    return tuple(classes)


def register():
    bpy.utils.register_classes_factory(_classes())[0]()


def unregister():
    bpy.utils.register_classes_factory(_classes())[1]()

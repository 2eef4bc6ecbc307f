"""Panels: they only draw; every button is an operator from `operators/`."""

import bpy

from .sidebar import classes

register, unregister = bpy.utils.register_classes_factory(classes)

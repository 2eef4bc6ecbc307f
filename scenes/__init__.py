"""Scenes BumpLab builds itself (the demo), from Blender's data API."""

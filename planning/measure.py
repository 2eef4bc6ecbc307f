"""Measure what the planner predicts: render a setup's UV probe (what every texture reads) and its coverage,
against true displacement at a high subdivision level, and time it.

Measured error in pixels = the larger of the 95th-percentile texture shift (`bake.metrics.texture_shift_px`,
over the pixels the setup, the reference and the flat surface all cover) and the mean silhouette shift
(`bake.metrics.silhouette_shift_px`); the planner's budget means the same.
"""

import statistics
import time

import bpy

from ..bake.metrics import coverage, silhouette_shift_px, texture_shift_px
from ..blender import render
from ..setup.techniques import options_for, set_up_and_evaluate

REFERENCE_LEVEL = 9


def set_up(scene, obj, technique, params):
    """Build one setup with BumpLab's setup code; returns its preparation time in seconds (with evaluation)."""
    settings = scene.bumplab
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        started = time.perf_counter()
        set_up_and_evaluate(scene, obj, technique, settings.height_image,
                            options_for(params, height_scale=settings.height_scale, filter=settings.filter,
                                        wrap=settings.wrap))
        return time.perf_counter() - started


def render_uv(scene, camera):
    # In the scene's own context: the probe finds materials through visibility in the context's view layer.
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        return render.render_uv(scene, camera)


class Measurement:
    """One object seen by one camera: the reference and the flat UV rendered once, then any setup."""

    def __init__(self, scene, obj, camera, *, reference_level=REFERENCE_LEVEL, repeats=1):
        self.scene, self.obj, self.camera, self.repeats = scene, obj, camera, repeats
        set_up(scene, obj, "DISPLACEMENT", {"subdivision": reference_level})
        self.reference_uv, self.reference_alpha, _ = render_uv(scene, camera)
        set_up(scene, obj, "BUMP", {})
        self.flat_uv, self.flat_alpha, _ = render_uv(scene, camera)

    def measure(self, technique, params):
        """{"error_px", "texture_px", "silhouette_px", "prep_s", "render_s" (median), "render_min_s"}."""
        prep = set_up(self.scene, self.obj, technique, params)
        times = []
        for _ in range(self.repeats):
            uv, alpha, seconds = render_uv(self.scene, self.camera)
            times.append(seconds)
        both = coverage(alpha, 0.999) & coverage(self.reference_alpha, 0.999) & coverage(self.flat_alpha, 0.999)
        texture = texture_shift_px(uv, self.reference_uv, self.flat_uv, both) or 0.0
        silhouette = silhouette_shift_px(alpha, self.reference_alpha)
        return {"error_px": max(texture, silhouette), "texture_px": texture, "silhouette_px": silhouette,
                "prep_s": prep, "render_s": statistics.median(times), "render_min_s": min(times)}

"""Measure every technique against a true-displacement reference: same object, same height data, same cameras.

1. Reference: the object with true displacement (Simple subdivision + Displace) at increasing subdivision
   levels until one more level changes the renders less than the render noise (two seeds of the same
   setup); that level and both figures are recorded.
2. Each setup of the sweep (technique and cost parameter) is built with BumpLab's own setup code, its
   preparation timed (tangents, bakes, modifier evaluation), then rendered from every camera.
3. Metrics from bake.metrics per render, then the report files (comparison.report).

Renders are cached in OUT/cache under a hash of everything that decides them (height pixels, scale, mesh,
cameras, render settings, setup, BumpLab and Blender versions), so changing one setup renders only that one.
Each entry is written atomically once all its renders are done, so an interrupted run (Ctrl+C stops before
the next render, see `interrupts`) leaves only complete entries and a re-run resumes from them; an entry
that cannot be read (truncated, foreign) is a miss and is rendered and written again.
"""

import hashlib
import json
import os
import platform
import statistics
import time
import zipfile
import zlib
from dataclasses import dataclass

import bpy
import numpy as np

from .. import interrupts
from ..atomic import atomic_write
from ..bake.metrics import compare_passes
from ..bake.resample import resample_height
from ..blender.images import image_height, new_data_image, write_pixels
from ..blender.mesh import content_hash
from ..blender.render import configure_render, render_passes
from ..errors import BumpLabError, CompareError
from ..manifest import read_manifest
from ..setup import techniques as setup
from . import report

TECHNIQUES = setup.TECHNIQUES


def sweep(quick, reference_level, techniques=None):
    """[(technique, params)] in cost order within each technique."""
    setups = [("BUMP", {})]
    if quick:
        setups += [("NORMAL", {"map_px": 256, "filter": "SOBEL"}), ("PARALLAX", {}),
                   ("POM", {"steps": 8, "refine": 5}), ("POM", {"steps": 32, "refine": 5})]
        levels = range(4, reference_level)  # below 4 the vertices alias the brick pattern
    else:
        setups += [("NORMAL", {"map_px": px, "filter": "SOBEL"}) for px in (256, 512, 1024, 2048, 4096)]
        setups += [("NORMAL", {"map_px": 1024, "filter": f})
                   for f in ("CENTRAL", "SCHARR", "PREWITT", "SOBEL5", "SPECTRAL")]
        setups += [("PARALLAX", {})]
        setups += [("POM", {"steps": s, "refine": r}) for s in (4, 8, 16, 32, 64) for r in (0, 5)]
        levels = list(range(2, reference_level + 1))
    setups += [("DISPLACEMENT", {"subdivision": level}) for level in sorted(set(levels))
               if 1 <= level < reference_level]
    if techniques:
        wanted = {t.upper() for t in techniques}
        setups = [s for s in setups if s[0] in wanted]
    return setups


def _digest(*parts):
    hasher = hashlib.sha256()
    for part in parts:
        hasher.update(part.tobytes() if isinstance(part, np.ndarray) else json.dumps(part, sort_keys=True).encode())
    return hasher.hexdigest()[:20]


class Comparison:
    """One object, its height image and scale, the cameras, and the render settings."""

    def __init__(self, scene, obj, image, scale, out_dir, *, samples, resolution, repeats=1, cameras=None):
        self.scene, self.obj, self.image, self.scale = scene, obj, image, scale
        self.out_dir = out_dir
        self.cache_dir = os.path.join(out_dir, "cache")
        self.samples, self.resolution, self.repeats = samples, tuple(resolution), repeats
        self.cameras = cameras or {o.name: o for o in sorted(scene.objects, key=lambda o: o.name)
                                   if o.type == 'CAMERA'}
        if not self.cameras:
            raise CompareError(f"scene '{scene.name}' has no camera to compare from")
        self.height = image_height(image)
        self.scene_key = _digest(self.height, scale, content_hash(obj), self._camera_state(),
                                 [samples, list(self.resolution)], read_manifest()["version"],
                                 bpy.app.version_string)
        self.rendered = 0

    def _camera_state(self):
        return {name: [list(map(float, row)) for row in cam.matrix_world] + [cam.data.lens, cam.data.type]
                for name, cam in self.cameras.items()}

    # -- one setup ---------------------------------------------------------------------------------------------

    def _height_image_for(self, params):
        size = params.get("map_px")
        if size is None or size == self.image.size[0] == self.image.size[1]:
            return self.image
        name = f"bumplab_compare_height_{size}"
        resampled = bpy.data.images.get(name)
        if resampled is None or tuple(resampled.size) != (size, size):
            if resampled is not None:
                bpy.data.images.remove(resampled)
            resampled = new_data_image(name, size, size)
        write_pixels(resampled, resample_height(self.height, size))
        return resampled

    def _apply(self, technique, params, seed):
        """Build the setup; returns the preparation time in seconds (setup plus depsgraph evaluation)."""
        settings = self.scene.bumplab
        settings.filter = params.get("filter", settings.filter)
        with bpy.context.temp_override(scene=self.scene, view_layer=self.scene.view_layers[0]):
            started = time.perf_counter()
            setup.set_up_and_evaluate(self.scene, self.obj, technique, self._height_image_for(params),
                                      setup.options_for(params, height_scale=self.scale,
                                                        filter=params.get("filter", "SOBEL"), wrap=True))
            prep = time.perf_counter() - started
        self.scene.cycles.seed = seed
        return prep

    def measure(self, technique, params, seed=0):
        """Passes per camera and timings for one setup, from the cache when nothing that decides them changed."""
        interrupts.check()  # before the setup too: building and evaluating it can take longer than its renders
        key = _digest(self.scene_key, technique, params, seed, self.repeats)
        cached = self._load(key)
        if cached is not None:
            return cached
        prep = self._apply(technique, params, seed)
        views, render_s = {}, []
        for view, camera in self.cameras.items():
            times = []
            for _ in range(self.repeats):
                passes, seconds = render_passes(self.scene, camera)
                times.append(seconds)
            views[view] = passes
            render_s.append(statistics.median(times))
            self.rendered += 1
        measured = {"prep_s": prep, "render_s": sum(render_s) / len(render_s), "views": views}
        self._store(key, measured)
        return measured

    def _load(self, key):
        path = os.path.join(self.cache_dir, key + ".npz")
        if not os.path.exists(path):
            return None
        try:
            with np.load(path) as data:
                meta = json.loads(str(data["meta"]))
                views = {view: {name: data[f"{view}/{name}"] for name in ("combined", "alpha", "normal", "depth")}
                         for view in meta["views"]}
                if set(views) != set(self.cameras):
                    return None
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error):
            return None  # truncated or not ours: a miss; the new entry replaces it
        return {"prep_s": meta["prep_s"], "render_s": meta["render_s"], "views": views, "cached": True}

    def _store(self, key, measured):
        os.makedirs(self.cache_dir, exist_ok=True)
        arrays = {f"{view}/{name}": array for view, passes in measured["views"].items()
                  for name, array in passes.items()}
        meta = {"prep_s": measured["prep_s"], "render_s": measured["render_s"], "views": list(measured["views"])}
        atomic_write(os.path.join(self.cache_dir, key + ".npz"),
                     lambda tmp: np.savez_compressed(tmp, meta=json.dumps(meta), **arrays))

    # -- the reference -----------------------------------------------------------------------------------------

    def _change(self, test, reference):
        """Worst change over the views: mean shading-normal angle and colour MAD."""
        per_view = [compare_passes(test["views"][v], reference["views"][v]) for v in self.cameras]
        return {"normal_err_mean_deg": max(m["normal_err_mean_deg"] or 0.0 for m in per_view),
                "mad": max(m["mad"] for m in per_view)}

    def find_reference(self, start_level, max_level):
        """Raise the subdivision level until one more level changes less than the render noise. CompareError
        when `max_level` leaves no level above `start_level` to compare with."""
        if max_level <= start_level:
            raise CompareError(f"the reference search starts at subdivision level {start_level} and compares it "
                               f"with the levels above, up to the highest level {max_level}: give a highest level "
                               f"above {start_level}")
        previous = self.measure("DISPLACEMENT", {"subdivision": start_level})
        noise = None
        for level in range(start_level + 1, max_level + 1):
            current = self.measure("DISPLACEMENT", {"subdivision": level})
            if noise is None:
                noise = self._change(self.measure("DISPLACEMENT", {"subdivision": level}, seed=1), current)
            change = self._change(current, previous)
            if change["normal_err_mean_deg"] <= noise["normal_err_mean_deg"] and change["mad"] <= noise["mad"]:
                return level, current, {"change_from_previous_level": change, "render_noise": noise,
                                        "converged": True}
            previous = current
        return max_level, previous, {"change_from_previous_level": change, "render_noise": noise,
                                     "converged": False}


def machine_info():
    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "system": platform.system(), "python": platform.python_version()}


def run(comparison, *, quick=True, techniques=None, start_level=4, max_level=9, log=print, progress=None):
    """Run the reference search and the sweep; write the report into comparison.out_dir; return report.md.

    `progress(done, total)` is called after each setup (the sidebar operator drives the cursor's progress)."""
    level, reference, convergence = comparison.find_reference(start_level, max_level)
    log(f"reference: displacement at subdivision {level} "
        f"({'converged' if convergence['converged'] else 'NOT converged'})")
    setups = sweep(quick, level, techniques)
    results, tiles = [], []
    for index, (technique, params) in enumerate(setups, start=1):
        measured = comparison.measure(technique, params)
        for view in comparison.cameras:
            metrics = compare_passes(measured["views"][view], reference["views"][view])
            results.append({"technique": technique, "params": params, "view": view,
                            "prep_s": measured["prep_s"], "render_s": measured["render_s"], **metrics})
            label = f"{technique} {report._params_text(params)}"
            report.write_thumbnail(os.path.join(comparison.out_dir, "thumbnails",
                                                f"{technique.lower()}_{report.slug(params)}_{view}.png"),
                                   measured["views"][view]["combined"])
            tiles.append((label, view, measured["views"][view]["combined"],
                          report.error_heatmap(measured["views"][view]["normal"], reference["views"][view]["normal"],
                                               measured["views"][view]["alpha"], reference["views"][view]["alpha"])))
        log(f"[{index}/{len(setups)}] {technique} {report._params_text(params)}"
            f"{' (cached)' if measured.get('cached') else ''}")
        if progress is not None:
            progress(index, len(setups))
    setup.clear([comparison.obj])
    interrupts.check()  # an interrupt during the last render stops before the report, which takes seconds
    document = {
        "reference": {"technique": "DISPLACEMENT", "subdivision": level, **convergence,
                      "object": comparison.obj.name, "height_image": comparison.image.name,
                      "height_scale_m": comparison.scale, "samples": comparison.samples,
                      "resolution": list(comparison.resolution), "views": list(comparison.cameras)},
        "results": results,
        "machine": machine_info(),
        "blender": bpy.app.version_string,
    }
    reference_tiles = {view: reference["views"][view]["combined"] for view in comparison.cameras}
    for view, combined in reference_tiles.items():
        report.write_thumbnail(os.path.join(comparison.out_dir, "thumbnails", f"reference_{view}.png"), combined)
    return report.write_report(comparison.out_dir, document, reference_tiles, tiles)


@dataclass
class Compared:
    report_md: str
    rendered: int  # views rendered (the rest came from the cache)


def compare(scene, obj, image, scale, out_dir, *, samples, resolution, full=False, techniques=None, start_level=6,
            max_level=9, cameras=None, log=print, progress=None):
    """The comparison's service for the operator and the command: Cycles configured on `scene`, the reference
    search and the sweep on `obj`, the report in `out_dir`. Raises a BumpLabError (CompareError for a failed
    render or an unwritable report)."""
    try:
        configure_render(scene, samples=samples, resolution=resolution)
        comparison = Comparison(scene, obj, image, scale, out_dir, samples=samples, resolution=resolution,
                                repeats=3 if full else 1, cameras=cameras)
        report_md = run(comparison, quick=not full, techniques=techniques, start_level=start_level,
                        max_level=max_level, log=log, progress=progress)
    except BumpLabError:
        raise
    except (OSError, RuntimeError) as error:  # a render Blender refused, a folder BumpLab cannot write
        raise CompareError(str(error)) from error
    return Compared(report_md, comparison.rendered)

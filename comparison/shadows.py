"""POM's self-shadowing against the shadows true displacement casts in the same sun: the shadowed area's
agreement (IoU) for each number of shadow steps.

`measure(scene, obj, sun, cameras, image, scale, shadow_steps=(4, 8, 16, 32), ...)`:

1. The probe: every material of the tile is replaced by a white Diffuse BSDF lit by the sun alone (the world
   off, no bounces; Cycles samples pixel centres, a filter of 0.01 px), times the setup's light visibility where
   POM has one. A second probe emits the cosine between the surface's true (geometric) normal and the sun. A
   point sample of a hard sun is then lit (radiance = C x cosine, C measured on the flat tile) or not, and a pixel
   is in shadow where its radiance is under half of C x cosine, or where it faces away from the sun. (The
   Diffuse keeps the geometric normal: a flat normal on sloped geometry would bring Cycles' shadowing term for
   bent normals, which darkens grazing light that nothing blocks.)
2. Reference: BumpLab's DISPLACEMENT setup (Simple subdivision at `level`, Displace): Cycles' shadow rays
   through real geometry.
3. POM with `shadow_light` = the sun and each shadow step count (0: POM without self-shadowing, for its time):
   the probe's Diffuse is multiplied by the
   setup's visibility (the Fac of its `bumplab_pom_shadow` mix), which is what the setup multiplies the
   artist's shader by.
4. Per camera and step count: IoU of the shadow masks over the pixels both cover, the share of pixels that
   disagree, the render time of the setup's own material (the tile's Principled BSDF with BumpLab's setup, no
   probe; median of `repeats`). For the "top" camera (straight down, where a pixel's centre sees a known UV) the
   numpy references as well: `bake.parallax.shadowed_exact` against the displacement render (a check of the
   reference itself) and `pom_shadow` against the POM render (a check of the node chain).

`write_report(out_dir, result)` writes `shadows.json` and `shadows.md` (atomically).
"""

import json
import os
import statistics
import tempfile
import time

import numpy as np

from ..atomic import write_text
from ..blender.images import image_height
from ..blender.render import configure_render, render_still
from ..errors import CompareError
from ..setup import techniques

PROBE_TAG = "bumplab_shadow_probe"
SHADOWED = 0.5  # a pixel is in shadow under this share of the lit radiance


def _render(scene, camera):
    """(H, W, 4) linear RGBA and seconds of one render from `camera`."""
    from ..bake.images import read_image

    previous = scene.camera
    scene.camera = camera
    fd, path = tempfile.mkstemp(prefix="bumplab_shadow_", suffix=".exr")
    os.close(fd)
    try:
        seconds = render_still(scene, path)
        return read_image(path), seconds
    finally:
        scene.camera = previous
        os.unlink(path)


def _add_probe(material, quantity, toward=None):
    """An active output: 'LIT', a white Diffuse (times the setup's light visibility where there is one), or
    'FACING', the emitted cosine between the true normal and `toward`."""
    tree = material.node_tree
    nodes = tree.nodes

    def new(kind, **settings):
        node = nodes.new(kind)
        node[PROBE_TAG] = 1
        for key, value in settings.items():
            setattr(node, key, value)
        return node

    if quantity == 'FACING':
        cosine = new("ShaderNodeVectorMath", operation='DOT_PRODUCT')
        tree.links.new(new("ShaderNodeNewGeometry").outputs["True Normal"], cosine.inputs[0])
        cosine.inputs[1].default_value = tuple(float(x) for x in toward)
        emission = new("ShaderNodeEmission")
        emission.inputs["Strength"].default_value = 1.0
        tree.links.new(cosine.outputs["Value"], emission.inputs["Color"])  # clamped at 0: facing away is 0
        shader = emission.outputs["Emission"]
    else:
        diffuse = new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        shader = diffuse.outputs["BSDF"]
        shadow = nodes.get("bumplab_pom_shadow")
        if shadow is not None:
            mix = new("ShaderNodeMixShader")
            tree.links.new(shadow.inputs["Fac"].links[0].from_socket, mix.inputs["Fac"])
            tree.links.new(shader, mix.inputs[2])
            shader = mix.outputs["Shader"]
    output = new("ShaderNodeOutputMaterial", target='ALL')
    tree.links.new(shader, output.inputs["Surface"])
    was_active = [n for n in nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output
                  and not n.get(PROBE_TAG)]
    output.is_active_output = True
    return was_active


def _remove_probe(material, was_active):
    nodes = material.node_tree.nodes
    for node in [n for n in nodes if n.get(PROBE_TAG)]:
        nodes.remove(node)
    for node in was_active:
        node.is_active_output = True


class _Lighting:
    """The sun alone: the world black, no bounces, pixel centres; put back afterwards."""

    def __init__(self, scene, sun):
        self.scene, self.sun = scene, sun

    def __enter__(self):
        scene, cycles = self.scene, self.scene.cycles
        self.saved = [(cycles, "max_bounces", 0), (cycles, "filter_width", 0.01),
                      (scene.render, "film_transparent", True)]
        self.hidden = [(o, o.hide_render) for o in scene.objects if o.type == 'LIGHT' and o != self.sun]
        for o, _ in self.hidden:
            o.hide_render = True
        self.saved = [(owner, name, getattr(owner, name), value) for owner, name, value in self.saved]
        for owner, name, _old, value in self.saved:
            setattr(owner, name, value)
        self.world = scene.world
        scene.world = None  # no world: no light but the sun's
        return self

    def __exit__(self, *exc):
        for owner, name, old, _value in reversed(self.saved):
            setattr(owner, name, old)
        for o, hidden in self.hidden:
            o.hide_render = hidden
        self.scene.world = self.world
        return False


def _probe_render(scene, obj, camera, quantity, toward=None):
    """RGBA of one probe render, the colour divided by coverage."""
    material = obj.active_material
    restore = _add_probe(material, quantity, toward)
    try:
        rgba, _seconds = _render(scene, camera)
    finally:
        _remove_probe(material, restore)
    rgba[..., :3] /= np.maximum(rgba[..., 3:4], 1e-6)
    return rgba


def _shadow_mask(scene, obj, camera, toward, lit):
    """(covered, shadowed): see the module docstring. `lit` is C."""
    rgba = _probe_render(scene, obj, camera, 'LIT')
    facing = _probe_render(scene, obj, camera, 'FACING', toward)
    covered = (rgba[..., 3] > 0.999) & (facing[..., 3] > 0.999)
    cosine = facing[..., 0]
    shadowed = covered & ((cosine <= 0.0) | (rgba[..., 0] < SHADOWED * lit * cosine))
    return covered, shadowed


def _render_time(scene, camera, repeats):
    """Median seconds of `repeats` renders of the setup's own material (no probe)."""
    return statistics.median(_render(scene, camera)[1] for _ in range(max(1, repeats)))


def iou(a, b):
    """|a & b| / |a | b| of two bool masks (1 when both are empty)."""
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def _pixel_uvs(shape):
    rows, cols = shape
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([(c + 0.5) / cols, 1.0 - (r + 0.5) / rows], axis=-1)


def _agreement(mask, reference, covered):
    return {"iou": float(iou(mask & covered, reference & covered)),
            "disagree": float(np.count_nonzero((mask != reference) & covered) / max(np.count_nonzero(covered), 1))}


def measure(scene, obj, sun, cameras, image, scale, shadow_steps=(4, 8, 16, 32), *, pom_steps=16, level=8,
            resolution=None, samples=4, repeats=1, log=None):
    """The comparison (see the module docstring) on the tile `obj` lit by the Sun lamp `sun`, from `cameras`
    ({view: camera}; the one named "top" must look straight down at the tile it frames exactly). Returns a
    JSON-ready dict; the tile is left without BumpLab's setup."""
    import bpy

    from ..bake.parallax import pom_shadow, shadowed_exact

    if sun.type != 'LIGHT' or sun.data.type != 'SUN':
        raise CompareError(f"'{sun.name}' is not a Sun lamp")
    # 1.5 pixels a texel: no pixel centre falls on a texel centre, where the bilinear relief has its kinks and
    # a point on one has two normals.
    resolution = resolution or 3 * image.size[0] // 2
    configure_render(scene, samples=samples, resolution=(resolution, resolution))
    scene.view_layers[0].update()  # the lamp's matrix_world, after whatever turned it
    height = image_height(image)
    toward = np.array(sun.matrix_world.to_3x3().normalized().col[2])
    options = {"height_scale": scale, "uv_map": "", "wrap": True}
    started = time.perf_counter()
    views = {}
    with _Lighting(scene, sun):
        techniques.clear([obj])
        flat = {view: _probe_render(scene, obj, camera, 'LIT') for view, camera in cameras.items()}
        # C: the flat tile's radiance over its cosine with the sun (the same for every view).
        lit = float(np.median(np.concatenate([rgba[..., 0][rgba[..., 3] > 0.999] for rgba in flat.values()])))
        lit /= max(float(toward[2]), 1e-6)
        techniques.set_up([obj], 'DISPLACEMENT', image, techniques.SetupOptions(subdivision=level, **options))
        for view, camera in cameras.items():
            covered, shadowed = _shadow_mask(scene, obj, camera, toward, lit)
            seconds = _render_time(scene, camera, repeats)
            views[view] = {"reference": {"render_s": seconds, "shadowed_share": float(shadowed[covered].mean())},
                           "pom": [], "_masks": (covered, shadowed)}
            if view == "top":
                exact = shadowed_exact(height, _pixel_uvs(shadowed.shape), toward, scale, (1.0, 1.0))
                views[view]["reference"]["numpy_exact"] = _agreement(shadowed, exact, covered)
        for steps in shadow_steps:
            techniques.set_up([obj], 'POM', image, techniques.SetupOptions(
                steps=pom_steps, refine=5, shadow_light=sun.name if steps else "", shadow_steps=max(steps, 1),
                **options))
            for view, camera in cameras.items():
                covered, shadowed = _shadow_mask(scene, obj, camera, toward, lit)
                seconds = _render_time(scene, camera, repeats)
                reference_covered, reference = views[view]["_masks"]
                both = covered & reference_covered
                row = {"shadow_steps": steps, "render_s": seconds, **_agreement(shadowed, reference, both),
                       "shadowed_share": float(shadowed[covered].mean())}
                if view == "top" and steps:
                    marched = pom_shadow(height, _pixel_uvs(shadowed.shape), toward, scale, (1.0, 1.0), steps) < 0.5
                    row["numpy_reference"] = _agreement(shadowed, marched, covered)
                    row["numpy_exact"] = _agreement(shadowed, exact, covered)
                views[view]["pom"].append(row)
                if log is not None:
                    log(f"{view}: {steps} shadow steps, IoU {row['iou']:.3f}")
        techniques.clear([obj])
    for view in views.values():
        del view["_masks"]
    angle = float(np.degrees(np.arccos(np.clip(toward[2], -1.0, 1.0))))
    return {"object": obj.name, "sun": sun.name, "sun_angle_deg": angle, "height_scale_m": float(scale),
            "map_px": list(image.size), "displacement_level": level, "pom_steps": pom_steps, "resolution": resolution,
            "samples": samples, "views": views, "seconds": time.perf_counter() - started,
            "blender": bpy.app.version_string}


def markdown(result):
    """The report section as Markdown."""
    lines = [
        "## Self-shadowing: POM against true displacement",
        "",
        f"`{result['object']}` ({result['map_px'][0]} x {result['map_px'][1]} px height, {result['height_scale_m']:g} m) "
        f"under the sun `{result['sun']}` {result['sun_angle_deg']:.0f}° from the normal; shadow masks of a "
        f"diffuse probe lit by the sun alone ({result['resolution']}² px, {result['samples']} sample(s) a pixel, "
        "at its centre), POM "
        f"({result['pom_steps']} steps + 5) with its shadow march against displacement at subdivision level "
        f"{result['displacement_level']}; Blender {result['blender']}.",
        "",
        "| view | shadow steps | IoU with displacement | pixels disagreeing | shadowed | render s "
        "| IoU with the exact shadow (numpy) | chain against its numpy march, pixels disagreeing |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for view, data in result["views"].items():
        reference = data["reference"]
        exact = reference.get("numpy_exact")
        exact_iou = f"{exact['iou']:.3f}" if exact else "–"
        lines.append(f"| {view} | displacement | – | – | {reference['shadowed_share']:.1%} | "
                     f"{reference['render_s']:.2f} | {exact_iou} | – |")
        for row in data["pom"]:
            exact, march = row.get("numpy_exact"), row.get("numpy_reference")
            lines.append(f"| {view} | {row['shadow_steps']} | {row['iou']:.3f} | {row['disagree']:.2%} | "
                         f"{row['shadowed_share']:.1%} | {row['render_s']:.2f} | "
                         + (f"{exact['iou']:.3f} | {march['disagree']:.2%} |" if exact else "– | – |"))
    return "\n".join(lines) + "\n"


def write_report(out_dir, result):
    """`shadows.json` and `shadows.md` in `out_dir` (made if missing); returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    json_path, md_path = os.path.join(out_dir, "shadows.json"), os.path.join(out_dir, "shadows.md")
    write_text(json_path, json.dumps(result, indent=2, sort_keys=True) + "\n")
    write_text(md_path, markdown(result))
    return json_path, md_path

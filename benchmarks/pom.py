"""`bumplab bench pom`: how many march steps steep parallax, POM and relief mapping need at grazing angles.

Two height fields on a 1 m tile (UV [0, 1]^2, one UV unit a metre), tiling:

* sinusoid  h = 0.5 + 0.5 sin(2π 4u) cos(2π 4v), 64² texels, height scale 0.05 m: its normal is analytic;
* bricks    the comparison's tile (`bricks_and_rivets(256, rows=4, bricks_per_row=2)`), height scale 0.03 m.

For each view angle (80° to 89° from the normal) and variant (`bake.parallax.VARIANTS`; RELIEF with 5 bisections):

1. numpy: `steps_for_accuracy` finds the steps for p99 hit error <= 0.5 texel on 8192 seeded rays in all
   directions; the table then measures on 8192 *other* rays (another seed): the p99 hit error against the exact
   intersection
   (`first_hit`) at 16, 64 and 256 steps and at the steps found, the p99 with the slope limited at 80° as the
   chain was before (RELIEF, 256 steps), and for the sinusoid the p99 shading-normal error at the steps found
   against the analytic normal at the exact hit, with the normal from the height (`height_normal_ts`) and from
   the baked Sobel normal map (`map_normal_ts`).
2. Cycles: the node chain (`shading.material_setup.build_parallax`, the normal from the height) on the tile
   rendered by an orthographic camera at that angle and azimuth `AZIMUTH` (CPU, 1 sample, one ray through each
   pixel centre; pixels stretched by 1/cos of the angle so the grazing tile fills the frame) through a UV probe
   and a normal probe, against the exact hit at each pixel's own UV from a render without the setup; beside it
   the numpy reference at the same pixels. The steps are `steps_for_accuracy`'s for that one view direction
   (`azimuth=`), which can need more than all directions together; where that is more than `--cycles-max-steps`
   or than this Blender's shader stack takes, the row renders the most it may.
"""

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..bake import parallax
from ..bake.heightfields import bricks_and_rivets
from ..bake.metrics import angle_between_deg
from ..bake.normals import height_to_normal

ANGLES = (80.0, 83.0, 85.0, 87.0, 89.0)
STEP_COUNTS = (16, 64, 256)
REFINE = 5
TARGET = 0.5
QUANTILE = 99.0
OLD_LIMIT = 80.0  # the slope limit the chain had before
AZIMUTH = 0.3  # radians; off the axes, so grazing rays do not run along the bricks' mortar


def add_arguments(parser):
    parser.add_argument("--angles", type=float, nargs="+", default=list(ANGLES), metavar="DEG",
                        help="view angles from the normal (default: 80 83 85 87 89)")
    parser.add_argument("--fields", nargs="+", default=["sinusoid", "bricks"], choices=["sinusoid", "bricks"])
    parser.add_argument("--rays", type=int, default=8192,
                        help="rays per search and per measurement (default 8192)")
    parser.add_argument("--max-steps", type=int, default=4096, help="largest step count searched (default 4096)")
    parser.add_argument("--no-cycles", action="store_true", help="numpy only")
    parser.add_argument("--resolution", type=int, default=128, help="Cycles probe renders: N x N px (default 128)")
    parser.add_argument("--cycles-max-steps", type=int, default=1024,
                        help="largest step count rendered (default 1024)")


# -- the fields -------------------------------------------------------------------------------------------------

class Field:
    """A height map on the 1 m tile, its height scale, and (when known) the analytic tangent-space normal."""

    def __init__(self, name, height, scale, normal=None):
        self.name, self.height, self.scale, self.normal = name, height.astype(np.float64), scale, normal
        rows, cols = height.shape
        self.normal_map = height_to_normal(height, (1.0 / cols, 1.0 / rows), scale, "sobel").astype(np.float64)


def sinusoid(size=64, periods=4, scale=0.05):
    w = 2.0 * np.pi * periods
    centres = (np.arange(size) + 0.5) / size
    height = 0.5 + 0.5 * np.sin(w * centres)[None, :] * np.cos(w * (1.0 - centres))[:, None]  # row 0: v = 1

    def normal(uv):
        u, v = uv[..., 0], uv[..., 1]
        du = 0.5 * w * np.cos(w * u) * np.cos(w * v) * scale
        dv = -0.5 * w * np.sin(w * u) * np.sin(w * v) * scale
        return np.stack([-du, -dv, np.ones_like(du)], axis=-1)

    return Field("sinusoid", height, scale, normal)


def bricks():
    return Field("bricks", bricks_and_rivets(256, rows=4, bricks_per_row=2), 0.03)


FIELDS = {"sinusoid": sinusoid, "bricks": bricks}


def view_ts(angle_deg, azimuth):
    """Unit directions towards the eye in tangent space (..., 3)."""
    a = math.radians(angle_deg)
    azimuth = np.asarray(azimuth, dtype=np.float64)
    return np.stack([math.sin(a) * np.cos(azimuth), math.sin(a) * np.sin(azimuth),
                     np.full_like(azimuth, math.cos(a))], axis=-1)


def _p(values):
    return float(np.percentile(values, QUANTILE)) if len(values) else float("nan")


# -- numpy ------------------------------------------------------------------------------------------------------

def numpy_rows(field, angle, rays, max_steps, seed=1):
    """One row per variant: steps found (seed 0) and errors on fresh rays (`seed`)."""
    rng = np.random.default_rng(seed)
    uv = rng.random((rays, 2))
    view = view_ts(angle, rng.random(rays) * 2.0 * np.pi)
    exact, _ = parallax.first_hit(field.height, uv, view, field.scale, (1.0, 1.0))
    old_limit = parallax.pom_uv(field.height, uv, view, field.scale, (1.0, 1.0), 256, REFINE,
                                max_angle=OLD_LIMIT)
    rows = []
    for variant in parallax.VARIANTS:
        found = parallax.steps_for_accuracy(field.height, field.scale, (1.0, 1.0), angle, variant, REFINE, TARGET,
                                            QUANTILE, max_steps=max_steps, rays=rays, seed=0)

        def hit(steps):
            return parallax.pom_uv(field.height, uv, view, field.scale, (1.0, 1.0), steps, REFINE, variant)

        errors = {steps: _p(parallax.hit_error_texels(hit(steps), exact, field.height.shape))
                  for steps in STEP_COUNTS + (found.steps,)}
        row = {"variant": variant, "march": found.march_texels, "errors": errors, "found": found,
               "old_limit": _p(parallax.hit_error_texels(old_limit, exact, field.height.shape))}
        if field.normal is not None:
            at = hit(found.steps)
            truth = field.normal(exact)
            row["normal_height"] = _p(angle_between_deg(
                parallax.height_normal_ts(field.height, at, field.scale, (1.0, 1.0)), truth))
            row["normal_map"] = _p(angle_between_deg(parallax.map_normal_ts(field.normal_map, at), truth))
        rows.append(row)
    return rows


def numpy_table(field, angles, rays, max_steps):
    """The Markdown lines, as they are measured."""
    has_normal = field.normal is not None
    head = ("| angle | march texels | variant | " + " | ".join(f"{s} steps" for s in STEP_COUNTS)
            + " | steps for p99 ≤ 0.5 | p99 there | 80° limit, 256 steps |"
            + (" normal p99 °: height / map |" if has_normal else ""))
    yield head
    yield "|" + "---:|" * (head.count("|") - 1)
    for angle in angles:
        for row in numpy_rows(field, angle, rays, max_steps):
            found = row["found"]
            steps = f"{found.steps}" if found.reached else f"> {found.steps}"
            cells = [f"{angle:g}°", f"{row['march']:.0f}", row["variant"]]
            cells += [f"{row['errors'][s]:.3f}" for s in STEP_COUNTS]
            cells += [steps, f"{row['errors'][found.steps]:.3f}", f"{row['old_limit']:.2f}"]
            if has_normal:
                cells.append(f"{row['normal_height']:.2f} / {row['normal_map']:.2f}")
            yield "| " + " | ".join(cells) + " |"


# -- Cycles -----------------------------------------------------------------------------------------------------

def _height_image(bpy, height):
    rows, cols = height.shape
    image = bpy.data.images.new("Height", cols, rows, float_buffer=True)
    rgba = np.ones((rows, cols, 4), dtype=np.float32)
    rgba[..., :3] = height[::-1, :, None]  # Blender stores rows bottom-up
    image.pixels.foreach_set(rgba.ravel())
    image.colorspace_settings.is_data = True
    return image


def _tile(bpy):
    import bmesh

    from .. import compat

    bm = bmesh.new()
    try:
        bm.loops.layers.uv.new("UVMap")
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=0.5, calc_uvs=True)
        mesh = bpy.data.meshes.new("Tile")
        bm.to_mesh(mesh)
    finally:
        bm.free()
    obj = bpy.data.objects.new("Tile", mesh)
    bpy.context.scene.collection.objects.link(obj)
    mesh.materials.append(compat.new_node_material("Tile"))
    return obj


def _probe(material, source=None):
    """Emission of the UV map (or of `source`, a normal, as 0.5 + 0.5 n); returns the Emission node."""
    tree = material.node_tree
    emission = tree.nodes.get("probe") or tree.nodes.new("ShaderNodeEmission")
    emission.name = "probe"
    if source is None:
        coords = tree.nodes.new("ShaderNodeTexCoord")
        tree.links.new(coords.outputs["UV"], emission.inputs["Color"])
    else:
        encode = tree.nodes.new("ShaderNodeVectorMath")
        encode.operation = 'MULTIPLY_ADD'
        encode.inputs[1].default_value = encode.inputs[2].default_value = (0.5, 0.5, 0.5)
        tree.links.new(source, encode.inputs[0])
        tree.links.new(encode.outputs[0], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], tree.get_output_node('ALL').inputs["Surface"])


def probe_camera(bpy, view, resolution, ortho_scale=1.5):
    """An orthographic camera looking along -`view` (world; on the flat tile also tangent space) at the origin,
    set up for probe renders: Cycles on the CPU, 1 sample, one ray through each pixel centre, transparent film,
    32-bit EXR, pixels stretched by 1 / view.z so the tilted tile fills the frame."""
    from mathutils import Vector

    view = Vector(tuple(view))
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type = 'ORTHO'
    camera.data.sensor_fit = 'HORIZONTAL'
    camera.data.ortho_scale = ortho_scale
    camera.location = 3.0 * view
    camera.rotation_euler = (-view).to_track_quat('-Z', 'Y').to_euler()
    scene = bpy.context.scene
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.filter_size = 0.01  # one ray through each pixel centre, the same ray in every render
    scene.render.film_transparent = True
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = min(200.0, 1.0 / view.z)
    scene.render.pixel_aspect_y = 1.0
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.image_settings.color_depth = '32'
    scene.view_settings.view_transform = 'Standard'
    return camera


def render_exr(bpy, path):
    """Render the scene into the EXR `path`; returns its (H, W, 4) float64 pixels, row 0 the top."""
    from ..bake.images import read_image

    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_image(str(path)).astype(np.float64)


class TileRender:
    """The tilted tile at one angle: each covered pixel's own UV, then the POM chain's hit UV and normal."""

    def __init__(self, bpy, field, angle, resolution, folder):
        self.bpy, self.field, self.angle, self.folder = bpy, field, angle, Path(folder)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.image = _height_image(bpy, field.height)
        self.obj = _tile(bpy)
        probe_camera(bpy, view_ts(angle, AZIMUTH), resolution)
        _probe(self.obj.active_material)
        plain = render_exr(bpy, self.folder / "plain.exr")
        self.covered = plain[..., 3] > 0.999
        self.uv = plain[self.covered][:, :2]
        self.view = view_ts(angle, AZIMUTH)
        self.exact, _ = parallax.first_hit(field.height, self.uv, self.view, field.scale, (1.0, 1.0))

    def measure(self, variant, steps):
        from ..blender.tangents import compute_tangents_for_object
        from ..shading import material_setup

        bpy, field = self.bpy, self.field
        material = self.obj.active_material
        material_setup.clear(material)
        _probe(material)
        compute_tangents_for_object(self.obj, "UVMap")
        start = time.perf_counter()
        material_setup.build_parallax(material, self.image, field.scale, "UVMap", "UVMap", (1.0, 1.0), "POM", steps,
                                      REFINE, variant=variant)
        build_s = time.perf_counter() - start
        start = time.perf_counter()
        hit = render_exr(bpy, self.folder / "hit.exr")[self.covered][:, :2]
        render_s = time.perf_counter() - start
        normal_in = material.node_tree.nodes["Principled BSDF"].inputs["Normal"]
        _probe(material, normal_in.links[0].from_socket)
        normal = render_exr(bpy, self.folder / "normal.exr")[self.covered][:, :3] * 2.0 - 1.0
        reference = parallax.pom_uv(field.height, self.uv, self.view, field.scale, (1.0, 1.0), steps, REFINE, variant)
        shape = field.height.shape
        error = parallax.hit_error_texels(hit, self.exact, shape)
        row = {"pixels": int(self.covered.sum()), "hit": _p(error), "over": float(np.mean(error > TARGET)),
               "numpy": _p(parallax.hit_error_texels(reference, self.exact, shape)),
               "chain_vs_numpy": float(parallax.hit_error_texels(hit, reference, shape).max()),
               "build_s": build_s, "render_s": render_s}
        if field.normal is not None:
            row["normal"] = _p(angle_between_deg(normal, field.normal(self.exact)))
        return row


def cycles_table(field, angles, rays, resolution, max_steps):
    """Per angle and variant: the steps for p99 <= 0.5 texel in the render's own view direction (numpy, as
    `steps_for_accuracy` with `azimuth`), then the chain rendered with them against the exact hit."""
    import bpy

    from .. import compat

    limit = compat.max_shader_texture_reads()
    has_normal = field.normal is not None
    yield ("| angle | variant | steps for this view | pixels | p99 hit, Cycles | over 0.5 texel | p99 hit, numpy | "
           "max Cycles − numpy | " + ("normal p99 ° (height) | " if has_normal else "") + "build s | render s |")
    yield "|" + "---:|" * (10 + has_normal)
    with tempfile.TemporaryDirectory() as folder:
        for angle in angles:
            render = TileRender(bpy, field, angle, resolution, folder)
            for variant in parallax.VARIANTS:
                most = max_steps if limit is None else min(max_steps, limit - parallax.pom_texture_reads(
                    0, REFINE, variant, "HEIGHT"))
                found = parallax.steps_for_accuracy(field.height, field.scale, (1.0, 1.0), angle, variant, REFINE,
                                                    TARGET, QUANTILE, max_steps=most, rays=rays, azimuth=AZIMUTH)
                cells = [f"{angle:g}°", variant]
                row = render.measure(variant, found.steps)  # not reached: the most this run renders
                cells += [f"{found.steps}" if found.reached else f"> {found.steps}, rendered {found.steps}",
                          f"{row['pixels']}", f"{row['hit']:.3f}", f"{100 * row['over']:.2f} %", f"{row['numpy']:.3f}",
                          f"{row['chain_vs_numpy']:.3f}"]
                if has_normal:
                    cells.append(f"{row['normal']:.2f}")
                cells += [f"{row['build_s']:.2f}", f"{row['render_s']:.2f}"]
                yield "| " + " | ".join(cells) + " |"


def run(args) -> int:
    import bpy

    print(f"Blender {bpy.app.version_string}; numpy {np.__version__}; {args.rays} rays per angle; "
          f"RELIEF with {REFINE} bisections; target p{QUANTILE:g} <= {TARGET} texel")
    for name in args.fields:
        field = FIELDS[name]()
        rows, cols = field.height.shape
        print(f"\n## {name}: {cols}x{rows} texels, height scale {field.scale} m on a 1 m tile (numpy)\n")
        for line in numpy_table(field, args.angles, args.rays, args.max_steps):
            print(line, flush=True)
        if args.no_cycles:
            continue
        print(f"\n## {name}: Cycles, {args.resolution}² px probe renders, view azimuth {AZIMUTH} rad\n")
        for line in cycles_table(field, args.angles, args.rays, args.resolution, args.cycles_max_steps):
            print(line, flush=True)
    return 0

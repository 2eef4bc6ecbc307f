"""Node groups for parallax offset mapping and parallax occlusion mapping (POM).

They compute exactly what `bake/parallax.py` computes (tests compare Cycles bakes and renders against it):

- `bumplab_view_shift`: the eye direction in tangent space -> UV shift per metre of height, with offset limiting.
- `bumplab_parallax_offset`: Kaneko's offset, uv + shift * height * scale.
- `bumplab_pom_clip`: not tiling, the part [Start, End] of the ray inside the UV tile (`bake.parallax.tile_interval`).
- `bumplab_pom_step`: one step of the march (`bake.parallax.pom_step`), with the height image inside because a
  shader group cannot take an image as input; one group per height image, reused by every step.
- `bumplab_pom_block`: `BLOCK` linear steps in one group, so a long march adds few nodes to the material.
- `bumplab_pom_resolve`: the hit between the last two samples (`bake.parallax.pom_resolve`): interpolated, or the
  first sample under the surface (steep parallax).
- `bumplab_height_normal`: the shading normal of the same bilinear height at the hit (`bake.parallax.height_normal_ts`).
- `bumplab_pom_shadow_step`: one step of the self-shadow march from the hit toward the light
  (`bake.parallax.shadow_step`); `build_pom_shadow` unrolls them and turns the occlusion into the light's
  visibility (`bake.parallax.pom_shadow`). `build_light_direction` is the direction towards a Sun lamp, driven by
  the lamp's world rotation, so the shadows follow the lamp when it turns.

Shader trees have no loops before shader Repeat Zones, so `build_pom_chain` unrolls 1 + steps (+ refine) steps,
in blocks. Groups carry `bumplab_group_version`; a file saved by an older BumpLab keeps its old groups for its old
materials, and a new setup builds new ones.
"""

import math

import bpy

from ..bake.parallax import CUT_T, check_variant
from .nodes import MARK, Builder, new_group

VIEW_SHIFT = "bumplab_view_shift"
PARALLAX_OFFSET = "bumplab_parallax_offset"
POM_STEP = "bumplab_pom_step"
POM_RESOLVE = "bumplab_pom_resolve"
POM_CLIP = "bumplab_pom_clip"
POM_BLOCK = "bumplab_pom_block"
BLOCK = 16  # linear steps per block group
HEIGHT_NORMAL = "bumplab_height_normal"
POM_SHADOW_STEP = "bumplab_pom_shadow_step"
SHADOW_STATE = ("Reached", "Occlusion")
# The world direction towards a lamp, R (0, 0, 1) for its world rotation R = Rz Ry Rx (a lamp shines along its
# local -Z): Blender's simple expressions, which run without Python and so in files whose scripts are not trusted.
LIGHT_EXPRESSIONS = ("cos(z)*sin(y)*cos(x)+sin(z)*sin(x)", "sin(z)*sin(y)*cos(x)-cos(z)*sin(x)", "cos(y)*cos(x)")
VERSION_KEY = "bumplab_group_version"
GROUP_VERSION = 2  # 2: the step's End and Bisect, the resolve's Interpolate, the block, clip and height normal
STATE = ("T Lo", "G Lo", "T Hi", "G Hi", "Found")


def limit_from_angle(max_angle_deg):
    """The group's Limit input: cot(max_angle), so the shift's slope never exceeds tan(max_angle)."""
    return 1.0 / math.tan(math.radians(max_angle_deg))


def _existing(name):
    group = bpy.data.node_groups.get(name)
    return group if group is not None and group.get(MARK) else None


def view_shift_group():
    group = _existing(VIEW_SHIFT)
    if group is not None:
        return group
    tree, gi, go = new_group(VIEW_SHIFT,
                             [("View", "Vector"), ("Tangent", "Vector"), ("Normal", "Vector"), ("Sign", "Float"),
                              ("UV per Metre", "Vector"), ("Limit", "Float")],
                             [("Shift", "Vector")])
    b = Builder(tree, mark=False)
    n = b.vmath("NORMALIZE", gi.outputs["Normal"])
    t_raw = gi.outputs["Tangent"]
    # Gram-Schmidt: the interpolated tangent is not exactly orthogonal to the interpolated normal.
    t = b.vmath("NORMALIZE", b.vmath("SUBTRACT", t_raw, b.vmath("SCALE", n, scale=b.vmath("DOT_PRODUCT", n, t_raw))))
    bitangent = b.vmath("SCALE", b.vmath("CROSS_PRODUCT", n, t), scale=gi.outputs["Sign"])
    view = gi.outputs["View"]
    x, y, z = (b.vmath("DOT_PRODUCT", view, axis) for axis in (t, bitangent, n))
    lateral = b.vmath("LENGTH", b.combine(x, y, 0.0))
    denominator = b.math("MAXIMUM", b.math("MAXIMUM", z, b.math("MULTIPLY", lateral, gi.outputs["Limit"])), 1e-6)
    pu, pv, _ = b.separate(gi.outputs["UV per Metre"])
    shift = b.combine(b.math("MULTIPLY", b.math("DIVIDE", x, denominator), pu),
                      b.math("MULTIPLY", b.math("DIVIDE", y, denominator), pv), 0.0)
    tree.links.new(shift, go.inputs["Shift"])
    return tree


def parallax_offset_group():
    group = _existing(PARALLAX_OFFSET)
    if group is not None:
        return group
    tree, gi, go = new_group(PARALLAX_OFFSET,
                             [("UV", "Vector"), ("Shift", "Vector"), ("Height", "Float"), ("Scale", "Float")],
                             [("UV", "Vector")])
    b = Builder(tree, mark=False)
    metres = b.math("MULTIPLY", gi.outputs["Height"], gi.outputs["Scale"])
    tree.links.new(b.vmath("ADD", gi.outputs["UV"], b.vmath("SCALE", gi.outputs["Shift"], scale=metres)),
                   go.inputs["UV"])
    return tree


def configure_height_texture(node, image, wrap=True):
    node.image = image
    node.interpolation = 'Linear'  # what bake.parallax.sample_bilinear reproduces
    node.extension = 'REPEAT' if wrap else 'EXTEND'


def _current_group(prefix, image=None, wrap=True):
    """A marked group of this family at the current version (for this height image and border mode), or None.

    By prefix, because Blender names a second group "name.001": an older BumpLab's group in the file keeps the
    plain name, and its successor must still be found the next time.
    """
    extension = 'REPEAT' if wrap else 'EXTEND'
    for group in bpy.data.node_groups:
        if group.get(MARK) and group.name.startswith(prefix) and group.get(VERSION_KEY) == GROUP_VERSION:
            if image is None:
                return group
            texture = _height_texture_of(group)
            if texture is not None and texture.image == image and texture.extension == extension:
                return group
    return None


def _height_texture_of(group):
    """The group's height texture: its own "Height" node, or that of the step group a block is made of."""
    texture = group.nodes.get("Height")
    if texture is None and "Steps" in group.nodes and group.nodes["Steps"].node_tree is not None:
        texture = group.nodes["Steps"].node_tree.nodes.get("Height")
    return texture


def _new_versioned_group(name, inputs, outputs):
    tree, gi, go = new_group(name, inputs, outputs)
    tree[VERSION_KEY] = GROUP_VERSION
    return tree, gi, go


def pom_step_group(image, wrap=True):
    """The step group for this height image, reused when one with the same image and border mode exists.

    Before a hit it advances by Step up to End; after one, Bisect = 1 probes the bracket's middle and Bisect = 0
    probes T Hi again, which changes nothing (the linear march has stopped).
    """
    group = _current_group(POM_STEP, image, wrap)
    if group is not None:
        return group
    tree, gi, go = _new_versioned_group(
        POM_STEP, [("UV", "Vector"), ("Shift", "Vector"), ("Top", "Float"), ("Span", "Float"), ("Scale", "Float"),
                   ("Step", "Float"), ("End", "Float"), ("Bisect", "Float")] + [(s, "Float") for s in STATE],
        [(s, "Float") for s in STATE])
    b = Builder(tree, mark=False)
    t_lo, g_lo, t_hi, g_hi, found = (gi.outputs[s] for s in STATE)
    lost = b.math("SUBTRACT", 1.0, found)
    advance = b.math("MINIMUM", b.math("ADD", t_lo, gi.outputs["Step"]), gi.outputs["End"])
    bisect = b.math("MULTIPLY", b.math("ADD", t_lo, t_hi), 0.5)
    after_hit = b.select(gi.outputs["Bisect"], b.math("SUBTRACT", 1.0, gi.outputs["Bisect"]), bisect, t_hi)
    t = b.select(found, lost, after_hit, advance)
    z = b.math("SUBTRACT", gi.outputs["Top"], b.math("MULTIPLY", t, gi.outputs["Span"]))
    uv = b.vmath("ADD", gi.outputs["UV"], b.vmath("SCALE", gi.outputs["Shift"], scale=z))
    texture = b.node("ShaderNodeTexImage", name="Height")
    configure_height_texture(texture, image, wrap)
    tree.links.new(uv, texture.inputs["Vector"])
    g = b.math("SUBTRACT", z, b.math("MULTIPLY", gi.outputs["Scale"], texture.outputs["Color"]))
    miss = b.math("GREATER_THAN", g, 0.0)
    hit = b.math("SUBTRACT", 1.0, miss)
    results = (b.select(hit, miss, t_lo, t), b.select(hit, miss, g_lo, g), b.select(hit, miss, t, t_hi),
               b.select(hit, miss, g, g_hi), b.math("MAXIMUM", found, hit))
    for name, socket in zip(STATE, results):
        tree.links.new(socket, go.inputs[name])
    return tree


STEP_INPUTS = ("UV", "Shift", "Top", "Span", "Scale", "Step", "End")


def pom_block_group(image, wrap=True):
    """BLOCK linear steps in one group: a march of n steps is n // BLOCK block nodes and the rest single steps.

    Cycles flattens groups, so the shader is the same; the material's tree holds BLOCK times fewer nodes and
    links, and adding a link to a tree costs time that grows with the tree (1.5 ms per link at 256 unrolled
    steps), so a long march builds in a fraction of the time.
    """
    group = _current_group(POM_BLOCK, image, wrap)
    if group is not None:
        return group
    step_group = pom_step_group(image, wrap)
    tree, gi, go = _new_versioned_group(POM_BLOCK, [(s, "Vector" if s in ("UV", "Shift") else "Float")
                                                    for s in STEP_INPUTS] + [(s, "Float") for s in STATE],
                                        [(s, "Float") for s in STATE])
    b = Builder(tree, mark=False)
    state = {name: gi.outputs[name] for name in STATE}
    for index in range(BLOCK):
        node = b.node("ShaderNodeGroup", name="Steps" if index == 0 else f"Step {index:02d}")
        node.node_tree = step_group
        for name in STEP_INPUTS:
            tree.links.new(gi.outputs[name], node.inputs[name])
        node.inputs["Bisect"].default_value = 0.0
        for name in STATE:
            tree.links.new(state[name], node.inputs[name])
        state = {name: node.outputs[name] for name in STATE}
    for name in STATE:
        tree.links.new(state[name], go.inputs[name])
    return tree


def pom_clip_group():
    """[Start, End]: the ray's t inside the UV tile [0, 1]^2 (`bake.parallax.tile_interval`)."""
    group = _current_group(POM_CLIP)
    if group is not None:
        return group
    tree, gi, go = _new_versioned_group(POM_CLIP, [("UV", "Vector"), ("Shift", "Vector"), ("Top", "Float"),
                                                   ("Span", "Float")],
                                        [("Start", "Float"), ("End", "Float")])
    b = Builder(tree, mark=False)
    origin = b.vmath("ADD", gi.outputs["UV"], b.vmath("SCALE", gi.outputs["Shift"], scale=gi.outputs["Top"]))
    direction = b.vmath("SCALE", gi.outputs["Shift"], scale=b.math("MULTIPLY", gi.outputs["Span"], -1.0))
    starts, ends = [0.0], [1.0]
    for c, d in zip(b.separate(origin)[:2], b.separate(direction)[:2]):
        tiny = b.math("LESS_THAN", b.math("ABSOLUTE", d), 1e-9)
        d = b.select(tiny, b.math("SUBTRACT", 1.0, tiny), 1e-9, d)
        at_zero = b.math("DIVIDE", b.math("MULTIPLY", c, -1.0), d)
        at_one = b.math("DIVIDE", b.math("SUBTRACT", 1.0, c), d)
        starts.append(b.math("MINIMUM", at_zero, at_one))
        ends.append(b.math("MAXIMUM", at_zero, at_one))
    tree.links.new(b.math("MAXIMUM", b.math("MAXIMUM", *starts[:2]), starts[2]), go.inputs["Start"])
    tree.links.new(b.math("MINIMUM", b.math("MINIMUM", *ends[:2]), ends[2]), go.inputs["End"])
    return tree


def pom_resolve_group():
    group = _current_group(POM_RESOLVE)
    if group is not None:
        return group
    tree, gi, go = _new_versioned_group(POM_RESOLVE,
                                        [("UV", "Vector"), ("Shift", "Vector"), ("Top", "Float"), ("Span", "Float"),
                                         ("Interpolate", "Float")] + [(s, "Float") for s in STATE[:4]],
                                        [("UV", "Vector")])
    b = Builder(tree, mark=False)
    t_lo, g_lo, t_hi, g_hi = (gi.outputs[s] for s in STATE[:4])
    denominator = b.math("SUBTRACT", g_lo, g_hi)
    positive = b.math("GREATER_THAN", denominator, 0.0)
    # Where the bracket is empty the denominator is bumped to keep the division finite; the fraction is 0 there.
    safe = b.math("ADD", denominator, b.math("SUBTRACT", 1.0, positive))
    interpolated = b.math("MULTIPLY", b.math("DIVIDE", g_lo, safe), positive)
    # Interpolate = 0 (steep parallax) takes the first sample under the surface: the fraction 1.
    interpolate = gi.outputs["Interpolate"]
    fraction = b.select(interpolate, b.math("SUBTRACT", 1.0, interpolate), interpolated, 1.0)
    t = b.math("ADD", t_lo, b.math("MULTIPLY", b.math("SUBTRACT", t_hi, t_lo), fraction))
    z = b.math("SUBTRACT", gi.outputs["Top"], b.math("MULTIPLY", t, gi.outputs["Span"]))
    tree.links.new(b.vmath("ADD", gi.outputs["UV"], b.vmath("SCALE", gi.outputs["Shift"], scale=z)), go.inputs["UV"])
    return tree


def height_normal_group(image, wrap=True):
    """The tangent-space normal of the bilinear height at UV, as a normal-map colour (0..1), from the height half a
    texel either side along u and v (`bake.parallax.height_normal_ts`); one group per height image. The half
    texel is an input, set from the image's size at each setup, so a group stays right when the image is resized."""
    group = _current_group(HEIGHT_NORMAL, image, wrap)
    if group is not None:
        return group
    tree, gi, go = _new_versioned_group(HEIGHT_NORMAL, [("UV", "Vector"), ("Scale", "Float"),
                                                        ("UV per Metre", "Vector"), ("Half Texel", "Vector")],
                                        [("Color", "Color")])
    b = Builder(tree, mark=False)
    per_metre = b.separate(gi.outputs["UV per Metre"])
    half = b.separate(gi.outputs["Half Texel"])
    slopes = []
    for axis in (0, 1):
        offset = b.combine(half[0], 0.0, 0.0) if axis == 0 else b.combine(0.0, half[1], 0.0)
        reads = []
        for operation in ("ADD", "SUBTRACT"):
            texture = b.node("ShaderNodeTexImage", name="Height" if not slopes and not reads else None)
            configure_height_texture(texture, image, wrap)
            tree.links.new(b.vmath(operation, gi.outputs["UV"], offset), texture.inputs["Vector"])
            reads.append(texture.outputs["Color"])
        per_uv = b.math("DIVIDE", b.math("SUBTRACT", *reads), b.math("MULTIPLY", half[axis], 2.0))
        slopes.append(b.math("MULTIPLY", per_uv, b.math("MULTIPLY", per_metre[axis], gi.outputs["Scale"])))
    normal = b.vmath("NORMALIZE", b.combine(b.math("MULTIPLY", slopes[0], -1.0), b.math("MULTIPLY", slopes[1], -1.0),
                                            1.0))
    tree.links.new(b.vmath("ADD", b.vmath("SCALE", normal, scale=0.5), (0.5, 0.5, 0.5)), go.inputs["Color"])
    return tree


def _group_node(builder, group, name, **values):
    node = builder.node("ShaderNodeGroup", name=name)
    node.node_tree = group
    for key, value in values.items():
        builder.link(value, node.inputs[key])
    return node


def build_view_shift(builder, view, tangent, normal, sign, uv_per_metre, max_angle_deg):
    node = _group_node(builder, view_shift_group(), "view_shift", View=view, Tangent=tangent, Normal=normal,
                       Sign=sign, Limit=limit_from_angle(max_angle_deg))
    node.inputs["UV per Metre"].default_value = (uv_per_metre[0], uv_per_metre[1], 0.0)
    return node.outputs["Shift"]


def build_parallax(builder, uv, shift, height, scale):
    node = _group_node(builder, parallax_offset_group(), "parallax_offset", UV=uv, Shift=shift, Height=height,
                       Scale=scale)
    return node.outputs["UV"]


def build_pom_chain(builder, uv, shift, image, scale, steps, refine, wrap=True, variant="RELIEF"):
    """Unrolled march: one entry sample, `steps` linear steps, `refine` bisections for RELIEF, then the resolve.

    Returns (hit UV, covered): covered is None when tiling, else a 0/1 socket, 0 where the ray leaves the tile or
    enters it under the relief (`bake.parallax.pom_hit`).
    """
    check_variant(variant)
    step_group = pom_step_group(image, wrap)
    top, span = max(scale, 0.0), abs(scale)
    if wrap:
        start, end, step = 0.0, 1.0, 1.0 / steps
    else:
        clip = _group_node(builder, pom_clip_group(), "pom_clip", UV=uv, Shift=shift, Top=top, Span=span)
        start, end = clip.outputs["Start"], clip.outputs["End"]
        step = builder.math("DIVIDE", builder.math("SUBTRACT", end, start), float(steps))
    state = {"T Lo": start, "G Lo": 0.0, "T Hi": end, "G Hi": 0.0, "Found": 0.0}
    shared = {"UV": uv, "Shift": shift, "Top": top, "Span": span, "Scale": scale, "End": end}

    def add(group, name, **values):
        node = _group_node(builder, group, name, **shared, **values, **state)
        return {name: node.outputs[name] for name in STATE}

    state = add(step_group, "pom_step_000", Step=0.0, Bisect=0.0)  # the entry sample
    if not wrap:
        # A ray that entered through the tile's side under the relief (start > 0 and a hit) or is never inside
        # the tile (start > end) is cut: marked in the state as found at t = -1, where every later sample misses
        # and leaves T Hi as it is. One more value carried along the chain would cost 5.3's shader stack a step.
        side_entry = builder.math("MULTIPLY", state["Found"], builder.math("GREATER_THAN", start, 0.0))
        inside = builder.math("SUBTRACT", 1.0, builder.math("GREATER_THAN", start, end))
        entry_ok = builder.math("MULTIPLY", builder.math("SUBTRACT", 1.0, side_entry), inside)
        cut = builder.math("SUBTRACT", 1.0, entry_ok)
        state["T Hi"] = builder.select(entry_ok, cut, state["T Hi"], CUT_T)
        state["Found"] = builder.math("MAXIMUM", state["Found"], cut)
    blocks, rest = divmod(steps, BLOCK)
    for index in range(blocks):
        state = add(pom_block_group(image, wrap), f"pom_block_{index:03d}", Step=step)
    for index in range(rest):
        state = add(step_group, f"pom_step_{1 + blocks * BLOCK + index:03d}", Step=step, Bisect=0.0)
    for index in range(refine if variant == "RELIEF" else 0):
        state = add(step_group, f"pom_bisect_{index:03d}", Step=step, Bisect=1.0)
    resolve = _group_node(builder, pom_resolve_group(), "pom_resolve", UV=uv, Shift=shift, Top=top, Span=span,
                          Interpolate=0.0 if variant == "STEEP" else 1.0, **{name: state[name] for name in STATE[:4]})
    if wrap:
        return resolve.outputs["UV"], None
    return resolve.outputs["UV"], builder.math("MULTIPLY", state["Found"],
                                               builder.math("GREATER_THAN", state["T Hi"], 0.5 * CUT_T))


def build_height_normal(builder, uv, image, scale, uv_per_metre, wrap=True):
    """The tangent-space normal colour of the height at `uv` (decode it with the tangent frame's group)."""
    node = _group_node(builder, height_normal_group(image, wrap), "height_normal", UV=uv, Scale=scale)
    node.inputs["UV per Metre"].default_value = (uv_per_metre[0], uv_per_metre[1], 0.0)
    node.inputs["Half Texel"].default_value = (0.5 / image.size[0], 0.5 / image.size[1], 0.0)
    return node.outputs["Color"]


# -- self-shadowing ---------------------------------------------------------------------------------------------

def pom_shadow_step_group(image, wrap=True):
    """One self-shadow step for this height image (`bake.parallax.shadow_step`), reused by every step."""
    group = _current_group(POM_SHADOW_STEP, image, wrap)
    if group is not None:
        return group
    tree, gi, go = _new_versioned_group(
        POM_SHADOW_STEP, [("Hit", "Vector"), ("Shift", "Vector"), ("Z Hit", "Float"), ("Dz", "Float"),
                          ("Rise", "Float"), ("Scale", "Float")] + [(s, "Float") for s in SHADOW_STATE],
        [(s, "Float") for s in SHADOW_STATE])
    b = Builder(tree, mark=False)
    dz = gi.outputs["Dz"]
    reached = b.math("ADD", gi.outputs["Reached"], dz)
    texture = b.node("ShaderNodeTexImage", name="Height")
    configure_height_texture(texture, image, wrap)
    tree.links.new(b.vmath("ADD", gi.outputs["Hit"], b.vmath("SCALE", gi.outputs["Shift"], scale=reached)),
                   texture.inputs["Vector"])
    above = b.math("SUBTRACT", b.math("MULTIPLY", gi.outputs["Scale"], texture.outputs["Color"]),
                   b.math("ADD", gi.outputs["Z Hit"], reached))
    # Cycles' Divide returns 0 for a zero divisor (a hit on the relief's top: nothing to march), as the reference.
    weight = b.math("SUBTRACT", 1.0, b.math("DIVIDE", b.math("SUBTRACT", reached, dz), gi.outputs["Rise"]))
    tree.links.new(reached, go.inputs["Reached"])
    tree.links.new(b.math("MAXIMUM", gi.outputs["Occlusion"], b.math("MULTIPLY", above, weight)),
                   go.inputs["Occlusion"])
    return tree


def build_light_direction(builder, light):
    """A world vector towards the Sun lamp `light` (an object): a Combine XYZ whose inputs are driven by the lamp's
    world rotation, so turning, parenting or animating the lamp moves the shadows; removing the node (clearing the
    setup) removes its drivers."""
    node = builder.node("ShaderNodeCombineXYZ", name="shadow_light", label=f"Towards {light.name}")
    for socket, expression in zip(node.inputs, LIGHT_EXPRESSIONS):
        driver = socket.driver_add("default_value").driver
        driver.type = 'SCRIPTED'
        driver.expression = expression
        for axis in "xyz":
            variable = driver.variables.new()
            variable.name = axis
            variable.type = 'TRANSFORMS'
            target = variable.targets[0]
            target.id = light
            target.transform_type = 'ROT_' + axis.upper()
            target.transform_space = 'WORLD_SPACE'
            target.rotation_mode = 'XYZ'  # whatever the lamp's own rotation mode
    return node.outputs["Vector"]


def build_pom_shadow(builder, hit_uv, shift, image, scale, steps, softness=0.0, wrap=True):
    """The light's visibility (0..1) at the POM hit `hit_uv`: `shift` is the UV shift per metre of height towards
    the light (`build_view_shift` of the light's direction); the march of `bake.parallax.pom_shadow`, `steps`
    unrolled steps after one read of the height at the hit (`bake.parallax.shadow_texture_reads`). Hard shadows
    for `softness` 0, Tatarchuk's fading ones above."""
    texture = builder.node("ShaderNodeTexImage", name="shadow_height", label="Height at the Hit")
    configure_height_texture(texture, image, wrap)
    builder.link(hit_uv, texture.inputs["Vector"])
    z_hit = builder.math("MULTIPLY", texture.outputs["Color"], scale)
    rise = builder.math("MAXIMUM", builder.math("SUBTRACT", max(scale, 0.0), z_hit), 0.0)
    if not wrap:
        # The clip group's ray is UV + Shift Top - Shift Span t: from the hit, up the light's ray by `rise`.
        clip = _group_node(builder, pom_clip_group(), "pom_shadow_clip", UV=hit_uv, Shift=shift, Top=0.0,
                           Span=builder.math("MULTIPLY", rise, -1.0))
        end = builder.math("MINIMUM", builder.math("MAXIMUM", clip.outputs["End"], 0.0), 1.0)
        rise = builder.math("MULTIPLY", rise, end)
    shared = {"Hit": hit_uv, "Shift": shift, "Z Hit": z_hit, "Dz": builder.math("DIVIDE", rise, float(steps)),
              "Rise": rise, "Scale": scale}
    state = {"Reached": 0.0, "Occlusion": 0.0}
    group = pom_shadow_step_group(image, wrap)
    for index in range(int(steps)):
        node = _group_node(builder, group, f"pom_shadow_step_{index:03d}", **shared, **state)
        state = {name: node.outputs[name] for name in SHADOW_STATE}
    occlusion = state["Occlusion"]
    if softness > 0.0 and scale != 0.0:
        visibility = builder.math("SUBTRACT", 1.0, builder.math("DIVIDE", occlusion, softness * abs(scale)))
        visibility.node.use_clamp = True
        return visibility
    return builder.math("SUBTRACT", 1.0, builder.math("GREATER_THAN", occlusion, 0.0))

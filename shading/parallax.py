"""Node groups for parallax offset mapping and parallax occlusion mapping (POM).

They compute exactly what `bake/parallax.py` computes (tests compare Cycles bakes against it):

- `bumplab_view_shift`: the eye direction in tangent space -> UV shift per metre of height, with offset limiting.
- `bumplab_parallax_offset`: Kaneko's offset, uv + shift * height * scale.
- `bumplab_pom_step`: one step of the march (`bake.parallax.pom_step`), with the height image inside because a
  shader group cannot take an image as input; one group per height image, reused by every step.
- `bumplab_pom_resolve`: linear interpolation between the last two samples (`bake.parallax.pom_resolve`).

Shader trees have no loops before shader Repeat Zones, so `build_pom_chain` unrolls 1 + steps + refine step nodes.
"""

import math

import bpy

from .nodes import MARK, Builder, new_group

VIEW_SHIFT = "bumplab_view_shift"
PARALLAX_OFFSET = "bumplab_parallax_offset"
POM_STEP = "bumplab_pom_step"
POM_RESOLVE = "bumplab_pom_resolve"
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


def pom_step_group(image, wrap=True):
    """The step group for this height image, reused when one with the same image and border mode exists."""
    extension = 'REPEAT' if wrap else 'EXTEND'
    for group in bpy.data.node_groups:
        if group.get(MARK) and group.name.startswith(POM_STEP):
            texture = group.nodes.get("Height")
            if texture is not None and texture.image == image and texture.extension == extension:
                return group
    tree, gi, go = new_group(POM_STEP,
                             [("UV", "Vector"), ("Shift", "Vector"), ("Top", "Float"), ("Span", "Float"),
                              ("Scale", "Float"), ("Step", "Float")] + [(s, "Float") for s in STATE],
                             [(s, "Float") for s in STATE])
    b = Builder(tree, mark=False)
    t_lo, g_lo, t_hi, g_hi, found = (gi.outputs[s] for s in STATE)
    lost = b.math("SUBTRACT", 1.0, found)
    advance = b.math("MINIMUM", b.math("ADD", t_lo, gi.outputs["Step"]), 1.0)
    bisect = b.math("MULTIPLY", b.math("ADD", t_lo, t_hi), 0.5)
    t = b.select(found, lost, bisect, advance)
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


def pom_resolve_group():
    group = _existing(POM_RESOLVE)
    if group is not None:
        return group
    tree, gi, go = new_group(POM_RESOLVE,
                             [("UV", "Vector"), ("Shift", "Vector"), ("Top", "Float"), ("Span", "Float")]
                             + [(s, "Float") for s in STATE[:4]],
                             [("UV", "Vector")])
    b = Builder(tree, mark=False)
    t_lo, g_lo, t_hi, g_hi = (gi.outputs[s] for s in STATE[:4])
    denominator = b.math("SUBTRACT", g_lo, g_hi)
    positive = b.math("GREATER_THAN", denominator, 0.0)
    # Where the bracket is empty the denominator is bumped to keep the division finite; the fraction is 0 there.
    safe = b.math("ADD", denominator, b.math("SUBTRACT", 1.0, positive))
    fraction = b.math("MULTIPLY", b.math("DIVIDE", g_lo, safe), positive)
    t = b.math("ADD", t_lo, b.math("MULTIPLY", b.math("SUBTRACT", t_hi, t_lo), fraction))
    z = b.math("SUBTRACT", gi.outputs["Top"], b.math("MULTIPLY", t, gi.outputs["Span"]))
    tree.links.new(b.vmath("ADD", gi.outputs["UV"], b.vmath("SCALE", gi.outputs["Shift"], scale=z)), go.inputs["UV"])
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


def build_pom_chain(builder, uv, shift, image, scale, steps, refine, wrap=True):
    """Unrolled march: one entry sample, `steps` linear steps, `refine` bisections, then the resolve group."""
    step_group = pom_step_group(image, wrap)
    top, span = max(scale, 0.0), abs(scale)
    state = {"T Lo": 0.0, "G Lo": 0.0, "T Hi": 1.0, "G Hi": 0.0, "Found": 0.0}
    for index in range(1 + steps + refine):
        node = _group_node(builder, step_group, f"pom_step_{index:03d}", UV=uv, Shift=shift, Top=top, Span=span,
                           Scale=scale, Step=0.0 if index == 0 else 1.0 / steps, **state)
        state = {name: node.outputs[name] for name in STATE}
    resolve = _group_node(builder, pom_resolve_group(), "pom_resolve", UV=uv, Shift=shift, Top=top, Span=span,
                          **{name: state[name] for name in STATE[:4]})
    return resolve.outputs["UV"]

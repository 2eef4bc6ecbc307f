"""`bumplab_tangent_decode`: the Normal Map node's tangent-space decode, from BumpLab's stored tangents.

It reproduces Cycles' `svm_node_normal_map` (tangent space) with `bumplab_tangent` / `bumplab_tangent_sign`
in place of the UV map's internal tangents, all in object space as Cycles does:

    c = 2 (Color - 0.5);  c.xy *= Strength;  c.z = mix(1, c.z, clamp(Strength))
    T = interpolated bumplab_tangent (unnormalized),  s = interpolated bumplab_tangent_sign
    n = the shading normal in object space, un-flipped on back faces
    N = normalize(c.x T + c.y s cross(n, T) + c.z n), to world space as a normal, flipped on back faces

One difference is left: Cycles uses the interpolated smooth normal before normalizing it; shader nodes only
see it normalized. Where the corner normals of a triangle agree to a few degrees the two renders agree to
~1e-6 (tests/test_tangent_render_parity.py); where they spread wide (Cycles shades smooth faces beside flat
faces with vertex normals that lean into the flat ones) they differ by up to a few percent there.
Without the attributes T is zero and N falls back to the shading normal, as the Normal Map node does.
Outputs also give the world-space tangent and the sign, for other tangent-space effects (parallax).
"""

import bpy

from ..blender.tangents import SIGN_ATTRIBUTE, TANGENT_ATTRIBUTE
from .nodes import MARK, Builder, new_group

TANGENT_DECODE = "bumplab_tangent_decode"


def ensure_tangent_decode_group() -> bpy.types.ShaderNodeTree:
    """The decode group, built once per file and reused by every material."""
    group = bpy.data.node_groups.get(TANGENT_DECODE)
    if group is not None and group.get(MARK):
        return group
    tree, gi, go = new_group(
        TANGENT_DECODE,
        [("Color", "Color"), ("Strength", "Float")],
        [("Normal", "Vector"), ("Tangent", "Vector"), ("Sign", "Float")],
    )
    color_socket = tree.interface.items_tree["Color"]
    color_socket.default_value = (0.5, 0.5, 1.0, 1.0)
    strength_socket = tree.interface.items_tree["Strength"]
    strength_socket.default_value = 1.0
    strength_socket.min_value = 0.0
    strength_socket.max_value = 10.0

    b = Builder(tree, mark=False)
    tangent = b.node("ShaderNodeAttribute", name="tangent", attribute_name=TANGENT_ATTRIBUTE,
                     attribute_type='GEOMETRY').outputs["Vector"]
    sign = b.node("ShaderNodeAttribute", name="tangent_sign", attribute_name=SIGN_ATTRIBUTE,
                  attribute_type='GEOMETRY').outputs["Fac"]
    backfacing = b.node("ShaderNodeNewGeometry", name="geometry").outputs["Backfacing"]
    # +1 on front faces, -1 on back faces: the texture-coordinate normal is already flipped on back faces.
    facing = b.math("MULTIPLY_ADD", backfacing, -2.0, 1.0)
    normal = b.vmath("SCALE", b.node("ShaderNodeTexCoord", name="texcoord").outputs["Normal"], scale=facing)

    decoded = b.vmath("SUBTRACT", b.vmath("SCALE", gi.outputs["Color"], scale=2.0), (1.0, 1.0, 1.0))
    cx, cy, cz = b.separate(decoded)
    strength = gi.outputs["Strength"]
    cx = b.math("MULTIPLY", cx, strength)
    cy = b.math("MULTIPLY", cy, strength)
    clamped = b.node("ShaderNodeClamp", name="strength_clamp")
    tree.links.new(strength, clamped.inputs["Value"])
    cz = b.math("MULTIPLY_ADD", b.math("SUBTRACT", cz, 1.0), clamped.outputs["Result"], 1.0)

    bitangent = b.vmath("SCALE", b.vmath("CROSS_PRODUCT", normal, tangent), scale=sign)
    combined = b.vmath("ADD",
                       b.vmath("ADD", b.vmath("SCALE", tangent, scale=cx), b.vmath("SCALE", bitangent, scale=cy)),
                       b.vmath("SCALE", normal, scale=cz))
    to_world = b.node("ShaderNodeVectorTransform", name="to_world", vector_type='NORMAL',
                      convert_from='OBJECT', convert_to='WORLD')
    tree.links.new(b.vmath("NORMALIZE", combined), to_world.inputs["Vector"])
    tree.links.new(b.vmath("SCALE", to_world.outputs["Vector"], scale=facing), go.inputs["Normal"])

    tangent_world = b.node("ShaderNodeVectorTransform", name="tangent_to_world", vector_type='VECTOR',
                           convert_from='OBJECT', convert_to='WORLD')
    tree.links.new(tangent, tangent_world.inputs["Vector"])
    tree.links.new(tangent_world.outputs["Vector"], go.inputs["Tangent"])
    tree.links.new(sign, go.inputs["Sign"])
    return tree

"""Small helpers for building shader node trees from Python: BumpLab-marked nodes, math, groups.

Every node made through `Builder` carries the custom property `bumplab` (and, for people reading the tree, a
`bumplab_` name); the property is how re-running a setup or clearing it finds exactly BumpLab's nodes and
nothing of the artist's.
"""

import bpy

MARK = "bumplab"
PREFIX = "bumplab_"


def is_bumplab(node) -> bool:
    # The mark, not the name: an artist may name a node anything, but only BumpLab sets the property.
    return bool(node.get(MARK))


class Builder:
    """Adds marked nodes to one tree, inside an optional frame, laid out left to right in creation order."""

    def __init__(self, tree, frame=None, origin=(0.0, 0.0), mark=True):
        self.tree = tree
        self.frame = frame
        self.origin = origin
        self.mark = mark
        self.count = 0

    def node(self, bl_idname, name=None, label="", **settings):
        node = self.tree.nodes.new(bl_idname)
        if self.mark:
            node[MARK] = 1
            node.name = PREFIX + (name or node.name)
        elif name:
            node.name = name
        if label:
            node.label = label
        for key, value in settings.items():
            setattr(node, key, value)
        node.location = (self.origin[0] + 180.0 * (self.count // 6), self.origin[1] - 140.0 * (self.count % 6))
        self.count += 1
        if self.frame is not None:
            node.parent = self.frame
        return node

    def link(self, value, socket):
        """Link a socket into `socket`, or set its default value when `value` is a plain number or tuple."""
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
        elif value is not None:
            socket.default_value = value

    def math(self, operation, a, b=None, c=None):
        node = self.node("ShaderNodeMath", operation=operation)
        for socket, value in zip(node.inputs, (a, b, c)):
            self.link(value, socket)
        return node.outputs[0]

    def vmath(self, operation, a, b=None, scale=None):
        node = self.node("ShaderNodeVectorMath", operation=operation)
        self.link(a, node.inputs[0])
        self.link(b, node.inputs[1])
        if scale is not None:
            self.link(scale, node.inputs["Scale"])
        return node.outputs["Value" if operation in {"DOT_PRODUCT", "LENGTH", "DISTANCE"} else "Vector"]

    def separate(self, vector):
        node = self.node("ShaderNodeSeparateXYZ")
        self.link(vector, node.inputs[0])
        return node.outputs["X"], node.outputs["Y"], node.outputs["Z"]

    def combine(self, x, y, z=0.0):
        node = self.node("ShaderNodeCombineXYZ")
        for socket, value in zip(node.inputs, (x, y, z)):
            self.link(value, socket)
        return node.outputs[0]

    def select(self, condition, inverse, a, b):
        """condition ? a : b, as condition * a + inverse * b: exact for a 0/1 condition and finite values."""
        return self.math("ADD", self.math("MULTIPLY", condition, a), self.math("MULTIPLY", inverse, b))


def new_group(name, inputs, outputs):
    """A new shader node group with the given (name, socket type) inputs and outputs; returns (tree, in, out)."""
    tree = bpy.data.node_groups.new(name, "ShaderNodeTree")
    tree[MARK] = 1
    for socket_name, kind in inputs:
        tree.interface.new_socket(socket_name, in_out="INPUT", socket_type=f"NodeSocket{kind}")
    for socket_name, kind in outputs:
        tree.interface.new_socket(socket_name, in_out="OUTPUT", socket_type=f"NodeSocket{kind}")
    group_in = tree.nodes.new("NodeGroupInput")
    group_in.location = (-400.0, 0.0)
    group_out = tree.nodes.new("NodeGroupOutput")
    group_out.location = (1800.0, 0.0)
    return tree, group_in, group_out


def remove_unused_groups():
    """Remove BumpLab's node groups nobody uses any more (groups used only by other such groups go too)."""
    changed = True
    while changed:
        changed = False
        for group in list(bpy.data.node_groups):
            if group.get(MARK) and group.users == 0:
                bpy.data.node_groups.remove(group)
                changed = True

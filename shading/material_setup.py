"""BumpLab's material setups: one labelled frame of marked nodes, the artist's wiring recorded and restored.

A setup never edits the artist's nodes. It adds nodes (inside the frame "bumplab_frame", each marked, see
`nodes.is_bumplab`) and re-links a few inputs of the artist's nodes: the Principled BSDFs' Normal, the Material
Output's Displacement, and for parallax every input fed by the UV map (or an unlinked Image Texture Vector).
Before re-linking an input, its original link (or the absence of one) is stored in the material's custom property
`bumplab_restore` (JSON), so `clear` puts back exactly what was there and a new setup always starts from the
artist's own tree.

The entries name the artist's nodes by identity, not by name: each node a setup re-links (the BSDF, the
Material Output, the node that fed the input, a UV consumer) gets the custom property `bumplab_node_id`, a mark
that stays with the node when the artist renames it, and through a save and reload or an undo, where a node
pointer would not. `clear` finds the nodes by that mark and removes it again.
"""

import json
import secrets

from ..choices import TECHNIQUE_LABELS
from ..errors import SetupError
from . import parallax as parallax_nodes
from .nodes import MARK, PREFIX, Builder, is_bumplab, remove_unused_groups

FRAME = PREFIX + "frame"
RESTORE_KEY = "bumplab_restore"
TECHNIQUE_KEY = "bumplab_technique"
METHOD_KEY = "bumplab_displacement_method"
NODE_ID = "bumplab_node_id"  # on an artist's node a setup re-linked: the identity bumplab_restore names it by


def principled_nodes(tree):
    return [n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled" and not is_bumplab(n)]


def material_output(tree):
    output = tree.get_output_node('ALL')
    if output is None:
        output = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"), None)
    return output


def check_material(material, need_principled=True):
    """Raise SetupError when `material` cannot take a BumpLab setup; changes nothing."""
    if material is None:
        raise SetupError("the object has no material")
    if material.library is not None or getattr(material, "override_library", None) is not None:
        raise SetupError(f"material '{material.name}' is linked from a library; make it local first")
    if material.node_tree is None:
        raise SetupError(f"material '{material.name}' does not use nodes")
    if need_principled and not principled_nodes(material.node_tree):
        raise SetupError(f"material '{material.name}' has no Principled BSDF")
    if material_output(material.node_tree) is None:
        raise SetupError(f"material '{material.name}' has no Material Output")


def has_setup(material) -> bool:
    tree = material.node_tree
    return RESTORE_KEY in material or (tree is not None and any(is_bumplab(n) for n in tree.nodes))


def _node_id(node):
    """The node's identity for `bumplab_restore`, marked on it the first time a setup records it."""
    identity = node.get(NODE_ID)
    if identity is None:
        identity = secrets.token_hex(6)
        node[NODE_ID] = identity
    return identity


def _socket_ref(socket):
    # The name only breaks a tie: a node the artist duplicated after the setup carries the same mark.
    return {"node": _node_id(socket.node), "name": socket.node.name, "socket": socket.identifier}


def _find(tree, ref, outputs):
    """The socket an entry of `bumplab_restore` names, or None when its node is gone."""
    if isinstance(ref, list):  # BumpLab 0.1.0 recorded [node name, socket identifier]
        node, identifier = tree.nodes.get(ref[0]), ref[1]
    else:
        marked = [n for n in tree.nodes if n.get(NODE_ID) == ref["node"]]
        node = next((n for n in marked if n.name == ref["name"]), marked[0] if marked else None)
        identifier = ref["socket"]
    if node is None:
        return None
    return next((s for s in (node.outputs if outputs else node.inputs) if s.identifier == identifier), None)


def _entry_key(ref):
    return tuple(ref) if isinstance(ref, list) else (ref["node"], ref["socket"])


class Recorder:
    """Re-links artist inputs, remembering each one's original link the first time it is touched."""

    def __init__(self, material):
        self.material = material
        self.tree = material.node_tree
        self.entries = json.loads(material.get(RESTORE_KEY, "[]"))
        self.touched = {_entry_key(e["to"]) for e in self.entries}

    def relink(self, source, target):
        to = _socket_ref(target)
        if _entry_key(to) not in self.touched:
            original = target.links[0].from_socket if target.is_linked else None
            self.entries.append({"to": to, "from": _socket_ref(original) if original is not None else None})
            self.touched.add(_entry_key(to))
            self.material[RESTORE_KEY] = json.dumps(self.entries)
        self.tree.links.new(source, target)


def clear(material):
    """Remove BumpLab's nodes from `material` and restore every input it re-linked, on the same nodes whatever
    they are called now; returns True if it had any."""
    tree = material.node_tree
    if tree is None or not has_setup(material):
        return False
    entries = json.loads(material.get(RESTORE_KEY, "[]"))
    for node in [n for n in tree.nodes if is_bumplab(n)]:
        tree.nodes.remove(node)  # also removes the drivers on its sockets (the self-shadow's light)
    _drop_empty_animation_data(tree)
    for entry in entries:
        target = _find(tree, entry["to"], outputs=False)
        if target is None or target.is_linked:
            continue  # the node is gone, or the artist wired this input anew since: theirs wins
        if entry["from"] is not None:
            source = _find(tree, entry["from"], outputs=True)
            if source is not None:
                tree.links.new(source, target)
    for node in tree.nodes:
        if NODE_ID in node:
            del node[NODE_ID]
    if METHOD_KEY in material:
        material.displacement_method = material[METHOD_KEY]
        del material[METHOD_KEY]
    for key in (RESTORE_KEY, TECHNIQUE_KEY):
        if key in material:
            del material[key]
    remove_unused_groups()
    return True


def _drop_empty_animation_data(tree):
    """The animation data the self-shadow's drivers brought, once they are gone (nothing else in it)."""
    data = tree.animation_data
    if data is not None and not data.drivers and data.action is None and not data.nla_tracks:
        tree.animation_data_clear()


def _builder(material, technique):
    tree = material.node_tree
    frame = tree.nodes.new("NodeFrame")
    frame.name = FRAME
    frame[MARK] = 1
    frame.label = "BumpLab: " + TECHNIQUE_LABELS[technique]
    anchor = principled_nodes(tree)[0].location if principled_nodes(tree) else material_output(tree).location
    material[TECHNIQUE_KEY] = technique
    return Builder(tree, frame=frame, origin=(anchor[0] - 1400.0, anchor[1] - 500.0))


def _uv_source(builder, uv_map):
    return builder.node("ShaderNodeUVMap", name="uv", uv_map=uv_map).outputs["UV"]


def _height_texture(builder, image, uv, interpolation='Linear', wrap=True):
    node = builder.node("ShaderNodeTexImage", name="height", label="Height", image=image,
                        interpolation=interpolation, extension='REPEAT' if wrap else 'EXTEND')
    builder.link(uv, node.inputs["Vector"])
    return node.outputs["Color"]


def build_bump(material, image, scale, uv_map, wrap=True):
    """Height -> Bump (Distance = height scale: heights in metres) -> every Principled BSDF's Normal."""
    recorder = Recorder(material)
    builder = _builder(material, "BUMP")
    height = _height_texture(builder, image, _uv_source(builder, uv_map), 'Cubic', wrap)
    for bsdf in principled_nodes(material.node_tree):
        bump = builder.node("ShaderNodeBump", name="bump")
        bump.inputs["Strength"].default_value = 1.0
        bump.inputs["Distance"].default_value = scale
        builder.link(height, bump.inputs["Height"])
        normal_in = bsdf.inputs["Normal"]
        if normal_in.is_linked:  # keep the artist's normal (e.g. a normal map) under the bump
            builder.link(normal_in.links[0].from_socket, bump.inputs["Normal"])
        recorder.relink(bump.outputs["Normal"], normal_in)


def build_normal_map(material, normal_image, uv_map, space='TANGENT'):
    """A baked normal map (tangent space, or object space for `space='OBJECT'`) through a Normal Map node into
    every Principled BSDF's Normal."""
    recorder = Recorder(material)
    builder = _builder(material, "NORMAL")
    texture = builder.node("ShaderNodeTexImage", name="normal_map", label="Normal Map", image=normal_image,
                           interpolation='Linear')
    builder.link(_uv_source(builder, uv_map), texture.inputs["Vector"])
    node = builder.node("ShaderNodeNormalMap", name="normal_map_decode", space=space, uv_map=uv_map)
    builder.link(texture.outputs["Color"], node.inputs["Color"])
    for bsdf in principled_nodes(material.node_tree):
        recorder.relink(node.outputs["Normal"], bsdf.inputs["Normal"])


def build_displacement(material, image, scale, midlevel, uv_map, wrap=True):
    """Height -> Displacement node (world space, metres) -> Material Output; method set to true displacement."""
    recorder = Recorder(material)
    builder = _builder(material, "DISPLACEMENT")
    height = _height_texture(builder, image, _uv_source(builder, uv_map), 'Cubic', wrap)
    node = builder.node("ShaderNodeDisplacement", name="displacement", space='WORLD')
    builder.link(height, node.inputs["Height"])
    node.inputs["Midlevel"].default_value = midlevel
    node.inputs["Scale"].default_value = scale
    recorder.relink(node.outputs["Displacement"], material_output(material.node_tree).inputs["Displacement"])
    if METHOD_KEY not in material:
        material[METHOD_KEY] = material.displacement_method
    material.displacement_method = 'DISPLACEMENT'


def uv_consumers(tree, uv_map, render_uv_map):
    """The artist's inputs that read the UV map: links from Texture Coordinate UV or a UV Map node naming it,
    and unlinked Image Texture vectors (they read the render UV map)."""
    targets = []
    same_as_render = uv_map in ("", render_uv_map)
    for link in tree.links:
        if is_bumplab(link.to_node) or is_bumplab(link.from_node):
            continue
        node, socket = link.from_node, link.from_socket
        if (node.bl_idname == "ShaderNodeTexCoord" and socket.identifier == "UV" and same_as_render) or \
                (node.bl_idname == "ShaderNodeUVMap" and node.uv_map in ((uv_map,) if not same_as_render
                                                                          else ("", render_uv_map))):
            targets.append(link.to_socket)
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeTexImage" and not is_bumplab(node) and same_as_render \
                and not node.inputs["Vector"].is_linked:
            targets.append(node.inputs["Vector"])
    return targets


def _tangent_decode(builder, name):
    """A `bumplab_tangent_decode` node: a tangent-space normal colour in, the world normal out; also the frame."""
    from .tangent_frame import ensure_tangent_decode_group

    decode = builder.node("ShaderNodeGroup", name=name)
    decode.node_tree = ensure_tangent_decode_group()
    return decode


def tangent_frame(builder):
    """World tangent, normal, bitangent sign and eye direction for the parallax view vector.

    The tangent and sign come from BumpLab's corner attributes (`bumplab_tangent_decode`), the same frame the
    baked normal maps are decoded with; `setup.techniques.apply` writes the attributes before building.
    """
    decode = _tangent_decode(builder, "tangent_frame")
    geometry = builder.node("ShaderNodeNewGeometry", name="geometry")
    return decode.outputs["Tangent"], geometry.outputs["Normal"], decode.outputs["Sign"], geometry.outputs["Incoming"]


def _cut_outside_the_tile(builder, recorder, tree, covered):
    """Not tiling, where the POM ray leaves the tile the surface is transparent: the artist's surface shader
    goes through a Mix Shader with a Transparent BSDF, by the march's coverage."""
    surface = material_output(tree).inputs["Surface"]
    if not surface.is_linked:
        return
    mix = builder.node("ShaderNodeMixShader", name="tile_cut")
    transparent = builder.node("ShaderNodeBsdfTransparent", name="tile_cut_transparent")
    builder.link(covered, mix.inputs["Fac"])
    builder.link(transparent.outputs["BSDF"], mix.inputs[1])
    builder.link(surface.links[0].from_socket, mix.inputs[2])
    recorder.relink(mix.outputs["Shader"], surface)


def _darken_by_shadow(builder, recorder, tree, visibility):
    """The artist's surface shader times the light's visibility: a Mix Shader with nothing in its first input
    (black), named `bumplab_pom_shadow`. The whole shader darkens, the world's light too: a material cannot tell
    one lamp's light from another's."""
    surface = material_output(tree).inputs["Surface"]
    if not surface.is_linked:
        return
    mix = builder.node("ShaderNodeMixShader", name="pom_shadow", label="Self-Shadow")
    builder.link(visibility, mix.inputs["Fac"])
    builder.link(surface.links[0].from_socket, mix.inputs[2])
    recorder.relink(mix.outputs["Shader"], surface)


def build_parallax(material, image, scale, uv_map, render_uv_map, uv_per_metre, technique="PARALLAX", steps=32,
                   refine=5, wrap=True, view=None, normal_image=None, *, variant="RELIEF", normal_source=None,
                   max_angle=None, shadow_light=None, shadow_steps=16, shadow_softness=0.0, light=None):
    """PARALLAX (Kaneko offset, Welsh limit) or POM (unrolled march); every UV consumer reads the shifted UV.

    POM's `variant` is STEEP, POM or RELIEF (`bake.parallax.VARIANTS`; `refine` counts RELIEF's bisections) and
    `max_angle` (default `bake.parallax.POM_MAX_ANGLE`) the steepest ray it follows. Not tiling (`wrap=False`),
    POM marches only inside the UV tile and the surface is transparent where the ray leaves it.
    The shading normal (`normal_source`): 'MAP' reads `normal_image` (the baked normal map of the same height) at
    the shifted UV, as parallax is used in practice: the offset alone moves texture detail but leaves the surface
    lit flat; 'HEIGHT' differences the height at the hit, which measured more accurate than the baked map
    (README). Unset, POM uses the map when it is given one and the height otherwise; PARALLAX the map. `view`
    replaces the eye direction (Geometry > Incoming) by a constant world vector: tests bake with it. Returns the
    output socket of the shifted UV.
    POM with `shadow_light` (a Sun lamp object; or `light`, a constant world direction towards a light, for tests)
    self-shadows: `shadow_steps` steps from the hit toward the light (`parallax.build_pom_shadow`, softness
    `shadow_softness`), and the surface shader is darkened by the light's visibility.
    """
    from ..bake import parallax as reference

    tree = material.node_tree
    targets = uv_consumers(tree, uv_map, render_uv_map)
    recorder = Recorder(material)
    builder = _builder(material, technique)
    uv = _uv_source(builder, uv_map)
    tangent, normal, sign, incoming = tangent_frame(builder)
    if view is not None:
        incoming = builder.combine(*view)
    covered = None
    if technique == "POM":
        normal_source = normal_source or ("MAP" if normal_image is not None else "HEIGHT")
        reference.check_variant(variant, normal_source)
        shift = parallax_nodes.build_view_shift(builder, incoming, tangent, normal, sign, uv_per_metre,
                                                max_angle or reference.POM_MAX_ANGLE)
        shifted, covered = parallax_nodes.build_pom_chain(builder, uv, shift, image, scale, steps, refine, wrap,
                                                          variant)
    else:
        normal_source = normal_source or "MAP"
        reference.check_variant(variant, normal_source)
        shift = parallax_nodes.build_view_shift(builder, incoming, tangent, normal, sign, uv_per_metre,
                                                max_angle or reference.PARALLAX_MAX_ANGLE)
        texture = builder.node("ShaderNodeTexImage", name="height", label="Height")
        parallax_nodes.configure_height_texture(texture, image, wrap)
        builder.link(uv, texture.inputs["Vector"])
        shifted = parallax_nodes.build_parallax(builder, uv, shift, texture.outputs["Color"], scale)
    for target in targets:
        recorder.relink(shifted, target)
    shading_normal = None
    if normal_source == "HEIGHT":
        # Its own decode node: feeding the frame's node would make a cycle (the march reads its tangent).
        decode = _tangent_decode(builder, "height_normal_decode")
        builder.link(parallax_nodes.build_height_normal(builder, shifted, image, scale, uv_per_metre, wrap),
                     decode.inputs["Color"])
        shading_normal = decode.outputs["Normal"]
    elif normal_image is not None:
        texture = builder.node("ShaderNodeTexImage", name="normal_map", label="Normal Map", image=normal_image,
                               interpolation='Linear', extension='REPEAT' if wrap else 'EXTEND')
        builder.link(shifted, texture.inputs["Vector"])
        map_decode = builder.node("ShaderNodeNormalMap", name="normal_map_decode", space='TANGENT', uv_map=uv_map)
        builder.link(texture.outputs["Color"], map_decode.inputs["Color"])
        shading_normal = map_decode.outputs["Normal"]
    if shading_normal is not None:
        for bsdf in principled_nodes(tree):
            recorder.relink(shading_normal, bsdf.inputs["Normal"])
    if technique == "POM" and (shadow_light is not None or light is not None):
        towards = builder.combine(*light) if light is not None else parallax_nodes.build_light_direction(
            builder, shadow_light)
        light_shift = parallax_nodes.build_view_shift(builder, towards, tangent, normal, sign, uv_per_metre,
                                                      max_angle or reference.POM_MAX_ANGLE)
        _darken_by_shadow(builder, recorder, tree, parallax_nodes.build_pom_shadow(
            builder, shifted, light_shift, image, scale, shadow_steps, shadow_softness, wrap))
    if covered is not None:
        _cut_outside_the_tile(builder, recorder, tree, covered)
    return shifted

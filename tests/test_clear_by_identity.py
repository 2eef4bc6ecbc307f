"""Clear restores the artist's links by node identity, not by name (issue 11, item 4).

Every node a setup re-links (the Principled BSDF, the artist's Normal Map, the Material Output, the artist's
group nodes and UV sources) is renamed between Set Up and Clear, also across a save and reload of the file
and across an undo; Clear must still put every link back on the same nodes, and leave no mark behind.
"""

import pytest

from test_materials import _height_image, _plane, _setup

RENAMES = {"Principled BSDF": "Shiny", "Artist Normal Map": "My Normals", "Material Output": "Out",
           "Artist Group": "Detail Group", "Artist UV Group": "UV Group", "Artist Coords": "Coords",
           "Artist Displacement": "My Displacement"}


def _group(bpy, name, input_type, output_type):
    tree = bpy.data.node_groups.new(name, "ShaderNodeTree")
    tree.interface.new_socket("In", in_out="INPUT", socket_type=input_type)
    tree.interface.new_socket("Out", in_out="OUTPUT", socket_type=output_type)
    group_in, group_out = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    tree.links.new(group_in.outputs[0], group_out.inputs[0])
    return tree


def _artist_tree(bpy, material):
    """The artist's wiring through every kind of node a setup re-links: a Normal Map into the BSDF's Normal, a
    group of theirs into the Base Color that reads the UV map, and their own displacement into the output."""
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdf = nodes["Principled BSDF"]
    normal_map = nodes.new("ShaderNodeNormalMap")
    normal_map.name = "Artist Normal Map"
    links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    coords = nodes.new("ShaderNodeTexCoord")
    coords.name = "Artist Coords"
    uv_group = nodes.new("ShaderNodeGroup")
    uv_group.node_tree = _group(bpy, "artist uv", "NodeSocketVector", "NodeSocketColor")
    uv_group.name = "Artist UV Group"
    links.new(coords.outputs["UV"], uv_group.inputs[0])
    links.new(uv_group.outputs[0], bsdf.inputs["Base Color"])
    detail = nodes.new("ShaderNodeGroup")
    detail.node_tree = _group(bpy, "artist detail", "NodeSocketFloat", "NodeSocketFloat")
    detail.name = "Artist Group"
    displacement = nodes.new("ShaderNodeDisplacement")
    displacement.name = "Artist Displacement"
    links.new(detail.outputs[0], displacement.inputs["Height"])
    links.new(displacement.outputs["Displacement"], nodes["Material Output"].inputs["Displacement"])


def _links(material):
    """The artist's links, each end named by what the node is (its original name), whatever it is called now."""
    original = {node.name: node.get("test_identity", node.name) for node in material.node_tree.nodes}
    return sorted((original[link.from_node.name], link.from_socket.identifier, original[link.to_node.name],
                   link.to_socket.identifier) for link in material.node_tree.links)


def _rename_all(material):
    for old, new in RENAMES.items():
        node = material.node_tree.nodes[old]
        node["test_identity"] = old  # how the test recognises the node; BumpLab never reads it
        node.name = new


def _marks(material):
    return sorted(key for node in material.node_tree.nodes for key in node.keys() if key.startswith("bumplab"))


@pytest.fixture
def artist(addon):
    bpy = addon
    _height_image(bpy)
    obj = _plane(bpy)
    _artist_tree(bpy, obj.active_material)
    return bpy, obj.active_material


SETUPS = [("BUMP", {}), ("PARALLAX", {}), ("POM", {"steps": 4, "refine": 1}),
          ("DISPLACEMENT", {"displacement_mode": 'MATERIAL'})]


@pytest.mark.parametrize("technique, options", SETUPS)
def test_clear_after_renaming_every_node_involved_restores_the_artists_links(artist, technique, options):
    bpy, material = artist
    before = _links(material)
    assert _setup(bpy, technique=technique, **options) == {'FINISHED'}
    assert _links(material) != before
    _rename_all(material)
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _links(material) == before
    assert _marks(material) == []


def test_clear_restores_onto_the_renamed_bsdf_not_a_new_node_that_took_its_name(artist):
    bpy, material = artist
    nodes = material.node_tree.nodes
    _setup(bpy, technique='BUMP')
    nodes["Principled BSDF"].name = "Shiny"
    newcomer = nodes.new("ShaderNodeBsdfPrincipled")
    newcomer.name = "Principled BSDF"
    bpy.ops.bumplab.clear_material()
    assert nodes["Shiny"].inputs["Normal"].links[0].from_node == nodes["Artist Normal Map"]
    assert not newcomer.inputs["Normal"].is_linked


@pytest.mark.parametrize("technique, options", SETUPS)
def test_clear_after_renames_and_a_save_and_reload_restores_the_artists_links(artist, tmp_path, technique,
                                                                               options):
    bpy, material = artist
    before = _links(material)
    _setup(bpy, technique=technique, **options)
    _rename_all(material)
    path = str(tmp_path / "renamed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    material = bpy.data.materials["Plane"]
    bpy.context.view_layer.objects.active = bpy.data.objects["Plane"]
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _links(material) == before
    assert _marks(material) == []


def test_clear_after_renames_undone_and_redone_restores_the_artists_links(artist):
    bpy, material = artist
    before = _links(material)
    bpy.ops.ed.undo_push(message="artist")
    _setup(bpy, technique='BUMP')
    bpy.ops.ed.undo_push(message="setup")
    _rename_all(bpy.data.materials["Plane"])
    bpy.ops.ed.undo_push(message="renamed")
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    bpy.ops.ed.undo_push(message="cleared")
    bpy.ops.ed.undo()  # back to the renamed setup: every ID pointer is stale now
    material = bpy.data.materials["Plane"]
    assert material.node_tree.nodes["Shiny"].inputs["Normal"].links[0].from_node.get("bumplab")
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _links(material) == before
    assert _marks(material) == []


def test_a_setup_saved_before_identities_still_clears_by_name(artist):
    """Files set up by BumpLab 0.1.0 recorded the links by node name: they still clear."""
    import json

    bpy, material = artist
    before = _links(material)
    _setup(bpy, technique='BUMP')
    old_format = [{"to": ["Principled BSDF", "Normal"], "from": ["Artist Normal Map", "Normal"]}]
    material["bumplab_restore"] = json.dumps(old_format)
    for node in material.node_tree.nodes:
        node.pop("bumplab_node_id", None)
    assert bpy.ops.bumplab.clear_material() == {'FINISHED'}
    assert _links(material) == before

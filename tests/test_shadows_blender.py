"""comparison.shadows: POM's self-shadow against the shadows true displacement casts in the same sun, and both
against the exact shadow of the height field (numpy), from straight above (64² map, 96² px, 1 sample)."""

import json

import pytest

bpy = pytest.importorskip("bpy")


def test_pom_shadows_converge_to_displacements_as_the_steps_grow(addon, tmp_path):
    from bumplab.comparison.shadows import markdown, measure, write_report
    from bumplab.scenes import shadows as scene

    obj, sun, cameras, image = scene.build(bpy.context.scene, height_size=64)
    material = obj.active_material
    nodes_before = len(material.node_tree.nodes)
    result = measure(bpy.context.scene, obj, sun, {"top": cameras["top"]}, image, scene.HEIGHT_SCALE,
                     shadow_steps=(2, 32), pom_steps=4, level=7, samples=1)
    top = result["views"]["top"]
    reference = top["reference"]
    assert abs(result["sun_angle_deg"] - scene.SUN[0]) < 1e-3
    assert 0.05 < reference["shadowed_share"] < 0.4  # a real share in shadow
    # The oracle checks itself: Cycles' shadow rays through the displaced mesh are the exact shadow.
    assert reference["numpy_exact"]["iou"] > 0.95
    coarse, fine = top["pom"]
    # The node chain is its numpy reference, pixel for pixel (float32 against float64: a few ties).
    assert coarse["numpy_reference"]["disagree"] < 0.005 and fine["numpy_reference"]["disagree"] < 0.005
    assert coarse["iou"] < 0.9 < fine["iou"]  # more steps, the displaced shadow
    assert fine["numpy_exact"]["iou"] > 0.95
    # The tile is left as it was; the report is written.
    assert len(material.node_tree.nodes) == nodes_before and not obj.modifiers
    json_path, md_path = write_report(str(tmp_path), result)
    assert json.loads(open(json_path).read())["views"]["top"]["pom"][1]["shadow_steps"] == 32
    assert "| top | 32 |" in markdown(result) and open(md_path).read() == markdown(result)

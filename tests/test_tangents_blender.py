"""BumpLab's MikkTSpace against Blender's own (`Mesh.calc_tangents()`), and the operator on real meshes."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab.bake.tangents import TangentError, mikktspace  # noqa: E402
from bumplab.operators import compute_tangents as op_tangents  # noqa: E402
from bumplab.blender.tangents import (  # noqa: E402
    SIGN_ATTRIBUTE,
    TANGENT_ATTRIBUTE,
    compute_tangents_for_object,
    mesh_arrays,
)

import tangent_corpus as corpus  # noqa: E402

MAX_ANGLE_DEG = 0.01


@pytest.fixture
def scene(blender):
    yield blender


@pytest.fixture
def operator_registered(blender):
    for cls in op_tangents.classes:
        bpy.utils.register_class(cls)
    try:
        yield blender
    finally:
        for cls in reversed(op_tangents.classes):
            bpy.utils.unregister_class(cls)


def assert_matches_oracle(ours, theirs, label):
    tangents, signs = ours
    want_tangents, want_signs = theirs
    assert np.isfinite(tangents).all() and np.isfinite(signs).all(), label
    angles = corpus.angles_deg(tangents, want_tangents)
    worst = int(np.argmax(angles)) if len(angles) else 0
    assert angles.max(initial=0) < MAX_ANGLE_DEG, (
        f"{label}: corner {worst} is {angles[worst]:.4g} deg off: {tangents[worst]} vs {want_tangents[worst]}"
    )
    bad_signs = np.flatnonzero(signs != want_signs)
    assert len(bad_signs) == 0, f"{label}: {len(bad_signs)} signs differ, first corner {bad_signs[:5]}"
    # Lengths agree too: unit where Blender's is unit, Blender's own fallback elsewhere.
    np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), np.linalg.norm(want_tangents, axis=1),
                               atol=1e-5, err_msg=label)


@pytest.mark.parametrize("name", sorted(corpus.TRI_QUAD_CORPUS))
def test_tri_quad_mesh_matches_calc_tangents(scene, name):
    obj = corpus.TRI_QUAD_CORPUS[name]()
    mesh = obj.data
    assert max(p.loop_total for p in mesh.polygons) <= 4
    ours = mikktspace(**mesh_arrays(mesh, corpus.UV_NAME))
    assert_matches_oracle(ours, corpus.oracle_tangents(mesh), name)


def test_mirrored_mesh_has_both_handednesses(scene):
    mesh = corpus.mirrored_shared_uvs().data
    _, signs = mikktspace(**mesh_arrays(mesh))
    share_left_handed = float((signs < 0).mean())
    assert 0.4 < share_left_handed < 0.6


def first_copy_oracle(mesh):
    """Oracle per corner of an n-gon mesh: calc_tangents() on the triangulated copy, read at each corner's
    first copy (where the triangles of one n-gon corner disagree, the contract picks the first), and how
    many corners have disagreeing copies."""
    copy, corner_of_copy = corpus.triangulated_ngon_copy(mesh)
    np.testing.assert_array_equal(corpus.corner_normals(copy), corpus.corner_normals(mesh)[corner_of_copy])
    want_tangents, want_signs = corpus.oracle_tangents(copy)
    first_copy = np.unique(corner_of_copy, return_index=True)[1]
    assert len(first_copy) == len(mesh.loops)
    disagree = np.zeros(len(mesh.loops), bool)
    np.logical_or.at(disagree, corner_of_copy, want_signs != want_signs[first_copy][corner_of_copy])
    return (want_tangents[first_copy], want_signs[first_copy]), int(disagree.sum())


@pytest.mark.parametrize("name", sorted(corpus.NGON_CORPUS))
def test_ngon_mesh_matches_calc_tangents_of_triangulated_copy(scene, name):
    mesh = corpus.NGON_CORPUS[name]().data
    assert max(p.loop_total for p in mesh.polygons) > 4
    ours = mikktspace(**mesh_arrays(mesh))
    oracle, _ = first_copy_oracle(mesh)
    assert_matches_oracle(ours, oracle, name)


def test_ngon_corner_takes_first_triangle_where_its_triangles_disagree(scene):
    mesh = corpus.ngon_suzanne_across_seams().data
    ours = mikktspace(**mesh_arrays(mesh))
    oracle, n_disagree = first_copy_oracle(mesh)
    assert n_disagree > 0, "the mesh should contain n-gons whose triangles disagree"
    assert_matches_oracle(ours, oracle, "first wins")


def test_operator_writes_corner_attributes(operator_registered):
    obj = corpus.uv_sphere()
    obj.select_set(True)
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}
    mesh = obj.data
    tangent_attribute = mesh.attributes[TANGENT_ATTRIBUTE]
    sign_attribute = mesh.attributes[SIGN_ATTRIBUTE]
    assert (tangent_attribute.data_type, tangent_attribute.domain) == ('FLOAT_VECTOR', 'CORNER')
    assert (sign_attribute.data_type, sign_attribute.domain) == ('FLOAT', 'CORNER')
    assert_matches_oracle(
        (corpus.read_attribute(mesh, TANGENT_ATTRIBUTE, 3), corpus.read_attribute(mesh, SIGN_ATTRIBUTE, 1)),
        corpus.oracle_tangents(mesh),
        "operator",
    )


def test_operator_runs_on_every_selected_mesh_and_leaves_edit_mode(operator_registered):
    first = corpus.cube()
    second = corpus.torus()
    for obj in (first, second):
        obj.select_set(True)
    bpy.context.view_layer.objects.active = second
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.bumplab.compute_tangents() == {'FINISHED'}
    assert bpy.context.mode == 'OBJECT'
    for obj in (first, second):
        assert TANGENT_ATTRIBUTE in obj.data.attributes


def test_rerun_replaces_attributes(operator_registered):
    obj = corpus.uv_sphere()
    obj.select_set(True)
    bpy.ops.bumplab.compute_tangents()
    # Move the UVs: the second run must overwrite, not keep or duplicate, the first result.
    uvs = np.empty(len(obj.data.loops) * 2, np.float32)
    layer = obj.data.uv_layers[corpus.UV_NAME]
    layer.data.foreach_get("uv", uvs)
    uvs = uvs.reshape(-1, 2)[:, ::-1].copy()
    layer.data.foreach_set("uv", uvs.ravel())
    bpy.ops.bumplab.compute_tangents()
    mesh = obj.data
    names = [a.name for a in mesh.attributes]
    assert names.count(TANGENT_ATTRIBUTE) == 1 and names.count(SIGN_ATTRIBUTE) == 1
    assert_matches_oracle(
        (corpus.read_attribute(mesh, TANGENT_ATTRIBUTE, 3), corpus.read_attribute(mesh, SIGN_ATTRIBUTE, 1)),
        corpus.oracle_tangents(mesh),
        "re-run",
    )


def test_named_uv_map_is_used(scene):
    obj = corpus.uv_sphere()
    mesh = obj.data
    second = mesh.uv_layers.new(name="Swapped")
    uvs = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[corpus.UV_NAME].data.foreach_get("uv", uvs)
    second.data.foreach_set("uv", uvs.reshape(-1, 2)[:, ::-1].ravel())
    compute_tangents_for_object(obj, uv_map="Swapped")
    assert_matches_oracle(
        (corpus.read_attribute(mesh, TANGENT_ATTRIBUTE, 3), corpus.read_attribute(mesh, SIGN_ATTRIBUTE, 1)),
        corpus.oracle_tangents(mesh, "Swapped"),
        "named uv map",
    )


def test_mesh_without_uv_map_is_a_clear_error(operator_registered):
    obj = without_uvs(corpus.cube())
    with pytest.raises(TangentError, match=r"(?i)no UV map.*|.*no UV map"):
        compute_tangents_for_object(obj)
    obj.select_set(True)
    with pytest.raises(RuntimeError, match="no UV map"):
        bpy.ops.bumplab.compute_tangents()
    assert TANGENT_ATTRIBUTE not in obj.data.attributes


@pytest.mark.parametrize("where", ["position", "uv"])
def test_nan_input_names_the_mesh_and_writes_nothing(scene, where):
    obj = corpus.uv_sphere()
    mesh = obj.data
    # foreach_set stores raw floats; setting one element through RNA would clamp inf to FLT_MAX.
    if where == "position":
        positions = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", positions)
        positions[10] = np.inf
        mesh.vertices.foreach_set("co", positions)
    else:
        uvs = np.empty(len(mesh.loops) * 2, np.float32)
        mesh.uv_layers[corpus.UV_NAME].data.foreach_get("uv", uvs)
        uvs[11] = np.nan
        mesh.uv_layers[corpus.UV_NAME].data.foreach_set("uv", uvs)
    with pytest.raises(TangentError) as info:
        compute_tangents_for_object(obj)
    message = str(info.value)
    assert mesh.name in message and obj.name in message
    assert ("positions" if where == "position" else "UVs") in message
    assert TANGENT_ATTRIBUTE not in mesh.attributes and SIGN_ATTRIBUTE not in mesh.attributes


def test_failure_on_one_selected_mesh_writes_none(operator_registered):
    good = corpus.cube()
    bad = corpus.torus()
    bad.data.vertices[0].co.z = float("nan")
    for obj in (good, bad):
        obj.select_set(True)
    with pytest.raises(RuntimeError, match=bad.data.name):
        bpy.ops.bumplab.compute_tangents()
    assert TANGENT_ATTRIBUTE not in good.data.attributes


def test_poll_explains_missing_mesh(operator_registered):
    assert not bpy.ops.bumplab.compute_tangents.poll()


def without_uvs(obj):
    layers = obj.data.uv_layers
    while len(layers):
        layers.remove(layers[0])
    return obj


def _cli_args(path, *extra):
    import argparse

    from bumplab.commands import tangents as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return command, parser.parse_args([str(path), *extra])


def test_cli_writes_named_object_and_saves(scene, tmp_path, capsys):
    sphere = corpus.uv_sphere()
    sphere.name = "Ball"
    without_uvs(corpus.cube())  # a second mesh that would fail
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))

    command, args = _cli_args(path, "--object", "Ball", "--save")
    assert command.run(args) == 0
    assert "Ball: " in capsys.readouterr().out
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    mesh = bpy.data.objects["Ball"].data
    assert_matches_oracle(
        (corpus.read_attribute(mesh, TANGENT_ATTRIBUTE, 3), corpus.read_attribute(mesh, SIGN_ATTRIBUTE, 1)),
        corpus.oracle_tangents(mesh),
        "cli",
    )


def test_cli_failure_names_file_and_object_and_does_not_save(scene, tmp_path, capsys):
    corpus.uv_sphere()
    cube_name = without_uvs(corpus.cube()).name
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    saved = path.stat().st_mtime_ns

    command, args = _cli_args(path, "--save")
    assert command.run(args) != 0
    err = capsys.readouterr().err
    # Opening the file replaced every ID: compare names only.
    assert str(path) in err and cube_name in err and "no UV map" in err
    assert path.stat().st_mtime_ns == saved

    command, args = _cli_args(path, "--object", "Nope")
    assert command.run(args) != 0
    assert "Nope" in capsys.readouterr().err

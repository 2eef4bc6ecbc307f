"""`bumplab bench tangents`: its spheres are what they claim, and both modes run (on tiny inputs)."""

import argparse

import numpy as np
import pytest

from bumplab.benchmarks import tangents as bench


def _args(*argv):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("segments, rings", [(8, 4), (512, 256)])
def test_sphere_has_the_primitives_counts(segments, rings):
    case = bench.uv_sphere_case(segments, rings)
    # Blender's primitive_uv_sphere_add: segments * (rings - 1) + 2 vertices, quads between rings, a fan at
    # each pole; 512 x 256 is the 523,264 corners.
    assert len(case["positions"]) == segments * (rings - 1) + 2
    assert len(case["corner_verts"]) == 4 * segments * (rings - 2) + 6 * segments
    assert sorted(set(case["face_sizes"].tolist())) == [3, 4]
    if segments == 512:
        assert len(case["corner_verts"]) == 523_264
    np.testing.assert_allclose(np.linalg.norm(case["positions"], axis=1), 1, atol=1e-6)


def test_sphere_faces_face_outwards_and_uvs_keep_their_orientation():
    case = bench.uv_sphere_case(16, 8)
    start = np.concatenate([[0], np.cumsum(case["face_sizes"])[:-1]])
    p = case["positions"][case["corner_verts"]].astype(np.float64)
    uv = case["corner_uvs"].astype(np.float64)
    # First triangle (0, 1, 2) of every face: geometric normal outwards, UV area positive.
    normal = np.cross(p[start + 1] - p[start], p[start + 2] - p[start])
    assert ((normal * p[start]).sum(axis=1) > 0).all()
    d1, d2 = uv[start + 1] - uv[start], uv[start + 2] - uv[start]
    assert (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0).all()


def test_shared_poles_give_every_pole_corner_one_uv():
    case = bench.uv_sphere_case(16, 8, shared_poles=True)
    pole = np.isin(case["corner_verts"], [0, len(case["positions"]) - 1])
    assert len(np.unique(case["corner_uvs"][pole], axis=0)) == 2


def test_speed_mode_runs_and_reports_every_number(blender, capsys):
    # The exit status says whether a ratio passed the limit: timing, which a unit test does not judge.
    assert bench.run(_args("--spheres", "8x4", "--repeat", "1", "--first-calls", "1")) in (0, 1)
    out = capsys.readouterr().out
    for what in ("warm: bumplab", "first: bumplab", "memory: peak", "targets:"):
        assert what in out, out


def test_fuzz_mode_checks_the_seeds_and_saves_nothing_without_mismatches(blender, tmp_path, capsys):
    assert bench.run(_args("--fuzz", "20", "--seed", "100", "--save-dir", str(tmp_path))) == 0
    out = capsys.readouterr().out
    assert "20 random meshes (seeds 100..119) and 4 clean ones" in out and "0 mismatches" in out
    assert list(tmp_path.iterdir()) == []

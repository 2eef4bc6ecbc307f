"""BumpLab's MikkTSpace against Blender's `calc_tangents()` on random meshes, and on the minimal mesh of every
mismatch fuzzing has found (`tests/data/tangent_regressions/*.json`, written by `bumplab bench tangents --fuzz`).

The generator and the shrinker are tested without bpy; the oracle comparisons need it.
"""

import collections
from pathlib import Path

import numpy as np
import pytest

from bumplab.benchmarks import tangent_fuzz as fuzz

# 50 cases, each a few dozen corners, and 10 clean ones: the comparison takes about a second. Thousands more:
# `bumplab bench tangents --fuzz N`.
SUITE_SEEDS = range(50)
CLEAN_SEEDS = range(10)
REGRESSIONS = sorted((Path(__file__).parent / "data" / "tangent_regressions").glob("*.json"))


# --------------------------------------------------------------------------------------------------
# The generator and the shrinker (no bpy)


def test_a_seed_names_one_case():
    a, b = fuzz.random_case(11), fuzz.random_case(11)
    for key in a:
        if a[key] is None:
            assert b[key] is None
        else:
            np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(fuzz.random_case(12)["corner_uvs"], a["corner_uvs"])


def test_suite_cases_hold_the_hard_cases():
    # The fuzzing only finds what its meshes contain: count the cases with each hard feature.
    cases_with = collections.Counter()
    for seed in SUITE_SEEDS:
        cases_with.update(name for name, count in fuzz.case_features(fuzz.random_case(seed)).items() if count)
    for name in ("triangles", "quads", "zero UV area", "mirrored UVs", "coincident positions",
                 "non-manifold edges", "signed zeros", "custom normals"):
        assert cases_with[name] >= 5, (name, dict(cases_with))
    assert cases_with["collinear positions"] >= 1, dict(cases_with)


def test_every_case_is_a_valid_tri_quad_mesh():
    for seed in SUITE_SEEDS:
        case = fuzz.random_case(seed)
        assert set(case["face_sizes"].tolist()) <= {3, 4}
        assert len(case["corner_verts"]) == case["face_sizes"].sum() == len(case["corner_uvs"])
        for face in fuzz.case_faces(case):
            verts = case["corner_verts"][face]
            assert len(set(verts.tolist())) == len(verts), f"seed {seed}: a face repeats a vertex"


def _zero_uv_area_faces(case):
    return sum(1 for f in range(len(case["face_sizes"])) if fuzz.case_features(fuzz.subcase(case, [f]))["zero UV area"])


def test_shrink_keeps_the_failure_and_nothing_else():
    case = fuzz.random_case(5)
    assert len(case["face_sizes"]) > 4 and _zero_uv_area_faces(case) >= 2

    def fails(c):
        return _zero_uv_area_faces(c) >= 2

    small = fuzz.shrink(case, fails)
    assert len(small["face_sizes"]) == 2 and fails(small)
    # Only the vertices the kept faces use remain, renumbered.
    assert sorted(set(small["corner_verts"].tolist())) == list(range(len(small["positions"])))


def test_saved_case_reads_back_bit_for_bit(tmp_path):
    case = next(c for c in map(fuzz.random_case, range(200))
                if c["corner_normals"] is not None and fuzz.case_features(c)["signed zeros"])
    path = tmp_path / "case.json"
    fuzz.save_case(str(path), case, "what went wrong")
    back, description = fuzz.load_case(str(path))
    assert description == "what went wrong"
    for key in case:
        got, want = np.asarray(back[key]), np.asarray(case[key])
        assert got.dtype == want.dtype and got.shape == want.shape, key
        # Compare bits: -0.0 must stay -0.0.
        np.testing.assert_array_equal(got.view(np.uint8), want.view(np.uint8), err_msg=key)


# --------------------------------------------------------------------------------------------------
# Against calc_tangents()


def test_random_meshes_match_calc_tangents(blender):
    mismatches = {seed: summary for seed in SUITE_SEEDS if (summary := fuzz.mismatch(fuzz.random_case(seed)))}
    assert not mismatches, (
        f"{len(mismatches)} of {len(SUITE_SEEDS)} random meshes differ from calc_tangents: {mismatches}; "
        "`bumplab bench tangents --fuzz N` shrinks and saves them"
    )


def test_clean_random_meshes_match_calc_tangents(blender, monkeypatch):
    # Clean meshes take the face-corner stages, which the hard cases above seldom reach.
    from bumplab.bake import tangents as core

    face_groups = core._face_groups
    used = []
    monkeypatch.setattr(core, "_face_groups", lambda *a: used.append(1) or face_groups(*a))
    mismatches = {seed: summary for seed in CLEAN_SEEDS
                  if (summary := fuzz.mismatch(fuzz.random_clean_case(seed)))}
    assert not mismatches, mismatches
    assert len(used) == len(CLEAN_SEEDS)


def test_regression_cases_are_present():
    assert REGRESSIONS, "tests/data/tangent_regressions holds no cases"


@pytest.mark.parametrize("path", REGRESSIONS, ids=[p.stem for p in REGRESSIONS])
def test_regression_case_matches_calc_tangents(blender, path):
    case, description = fuzz.load_case(str(path))
    assert fuzz.mismatch(case) is None, description

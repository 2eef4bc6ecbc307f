"""Error metrics against known answers (pure numpy)."""

import math

import numpy as np
import pytest

from bumplab.bake import metrics


def _passes(h=8, w=8, tilt_deg=0.0, alpha=None, depth=2.0, colour=0.5):
    t = math.radians(tilt_deg)
    normal = np.zeros((h, w, 3))
    normal[...] = (math.sin(t), 0.0, math.cos(t))
    return {
        "normal": normal,
        "combined": np.full((h, w, 4), colour),
        "alpha": np.ones((h, w)) if alpha is None else alpha,
        "depth": np.full((h, w), depth),
    }


def test_reference_against_itself_is_error_free():
    ref = _passes()
    result = metrics.compare_passes(ref, ref)
    assert result["normal_err_mean_deg"] == 0.0 and result["normal_err_p95_deg"] == 0.0
    assert result["psnr_db"] == math.inf
    assert result["mad"] == 0.0 and result["silhouette_iou"] == 1.0 and result["depth_err"] == 0.0


def test_a_tilted_normal_reads_back_as_its_angle_even_when_tiny():
    for tilt in (0.005, 1.0, 30.0, 179.0):
        mean, p95 = metrics.normal_error_deg(_passes(tilt_deg=tilt)["normal"], _passes()["normal"],
                                             np.ones((8, 8), bool))
        assert mean == pytest.approx(tilt, rel=1e-9) and p95 == pytest.approx(tilt, rel=1e-9)


def test_normal_length_does_not_matter():
    a = _passes(tilt_deg=10.0)["normal"] * 7.0
    assert metrics.normal_error_deg(a, _passes()["normal"], np.ones((8, 8), bool))[0] == pytest.approx(10.0)


def test_psnr_and_mad_of_a_constant_offset():
    ref, test = _passes(colour=0.5), _passes(colour=0.6)
    result = metrics.compare_passes(test, ref)
    assert result["mad"] == pytest.approx(0.1)
    assert result["psnr_db"] == pytest.approx(20.0)  # 10 log10(1 / 0.01)


def test_silhouette_iou_counts_covered_pixels():
    alpha = np.zeros((4, 4)); alpha[:, :2] = 1.0        # left half
    shifted = np.zeros((4, 4)); shifted[:, 1:3] = 1.0   # one column over
    assert metrics.silhouette_iou(alpha, shifted) == pytest.approx(4 / 12)
    assert metrics.silhouette_iou(np.zeros((4, 4)), np.zeros((4, 4))) == 1.0


def test_normal_and_depth_use_only_pixels_both_cover():
    ref = _passes(depth=2.0)
    alpha = np.ones((8, 8)); alpha[:, 4:] = 0.0
    test = _passes(depth=2.5, tilt_deg=5.0, alpha=alpha)
    test["normal"][:, 4:] = (1.0, 0.0, 0.0)      # garbage where the test image is empty
    test["depth"][:, 4:] = 1000.0
    result = metrics.compare_passes(test, ref)
    assert result["normal_err_mean_deg"] == pytest.approx(5.0)
    assert result["depth_err"] == pytest.approx(0.5)
    assert result["silhouette_iou"] == pytest.approx(0.5)


def test_nothing_covered_by_both_gives_none_not_nan():
    empty = _passes(alpha=np.zeros((8, 8)))
    result = metrics.compare_passes(empty, _passes())
    assert result["normal_err_mean_deg"] is None and result["depth_err"] is None
    assert result["silhouette_iou"] == 0.0


def test_nan_and_shape_mismatch_are_clear_errors():
    bad = _passes()
    bad["depth"][0, 0] = np.nan
    with pytest.raises(metrics.MetricError, match="depth contains NaN"):
        metrics.compare_passes(bad, _passes())
    with pytest.raises(metrics.MetricError, match="shapes differ"):
        metrics.compare_passes(_passes(h=4), _passes())

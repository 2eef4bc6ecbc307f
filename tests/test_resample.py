"""Resampling height maps: block means when shrinking by a whole factor, bilinear otherwise."""

import numpy as np
import pytest

from bumplab.bake.resample import resample_height


def test_whole_factor_downsampling_averages_blocks():
    height = np.arange(16, dtype=np.float32).reshape(4, 4)
    assert resample_height(height, 2).tolist() == [[2.5, 4.5], [10.5, 12.5]]


def test_upsampling_a_linear_ramp_stays_linear_away_from_the_wrap():
    ramp = np.tile(np.arange(8, dtype=np.float32), (8, 1))
    up = resample_height(ramp, 16)
    inner = up[:, 2:-2]
    assert np.allclose(np.diff(inner, axis=1), 0.5, atol=1e-5)
    assert np.allclose(up[0], up[-1])


def test_mean_is_kept_and_same_size_is_a_copy():
    rng = np.random.default_rng(3)
    height = rng.random((12, 12), dtype=np.float32)
    assert resample_height(height, 5).mean() == pytest.approx(height.mean(), abs=0.05)
    same = resample_height(height, 12)
    assert np.array_equal(same, height) and same is not height


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        resample_height(np.zeros((0, 3)), 4)
    with pytest.raises(ValueError):
        resample_height(np.zeros((3, 3)), 0)

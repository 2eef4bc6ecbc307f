"""The demo's procedural height map: range, tiling, and the features it promises."""

import numpy as np
import pytest

from bumplab.bake.heightfields import bricks_and_rivets


def test_heights_are_float32_in_unit_range():
    height = bricks_and_rivets(128)
    assert height.dtype == np.float32 and height.shape == (128, 128)
    assert 0.0 <= height.min() and height.max() <= 1.0
    assert np.isfinite(height).all()


def test_the_map_tiles_seamlessly():
    # Differences across the wrap seam look like differences inside the map.
    height = bricks_and_rivets(256).astype(np.float64)
    inner_u = np.abs(np.diff(height, axis=1)).max()
    inner_v = np.abs(np.diff(height, axis=0)).max()
    assert np.abs(height[:, 0] - height[:, -1]).max() <= inner_u + 1e-6
    assert np.abs(height[0, :] - height[-1, :]).max() <= inner_v + 1e-6


def test_mortar_bricks_and_rivets_are_all_present():
    height = bricks_and_rivets(256)
    assert (height < 0.01).mean() > 0.02          # mortar joints
    assert np.isclose(height, 0.6, atol=1e-3).mean() > 0.3  # flat brick faces
    assert height.max() > 0.9                     # rivet domes on top of the faces


def test_bad_sizes_are_rejected():
    with pytest.raises(ValueError):
        bricks_and_rivets(0)

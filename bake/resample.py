"""Resample a tiling height map to another square size (no bpy).

Downsampling by a whole factor averages blocks (no aliasing of the detail it removes); any other size samples
bilinearly with wrap-around at texel centres. Row 0 stays the top of the image.
"""

import numpy as np


def resample_height(height, size):
    height = np.asarray(height, dtype=np.float32)
    if height.ndim != 2 or 0 in height.shape:
        raise ValueError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if size < 1:
        raise ValueError(f"size must be positive, got {size}")
    rows, cols = height.shape
    if (rows, cols) == (size, size):
        return height.copy()
    if rows % size == 0 and cols % size == 0:
        return height.reshape(size, rows // size, size, cols // size).mean(axis=(1, 3), dtype=np.float64) \
            .astype(np.float32)
    centres = (np.arange(size) + 0.5) / size
    y = centres * rows - 0.5
    x = centres * cols - 0.5
    y0, x0 = np.floor(y).astype(np.int64), np.floor(x).astype(np.int64)
    fy, fx = (y - y0)[:, None], (x - x0)[None, :]
    r0, r1 = y0 % rows, (y0 + 1) % rows
    c0, c1 = x0 % cols, (x0 + 1) % cols
    top = height[r0][:, c0] * (1 - fx) + height[r0][:, c1] * fx
    bottom = height[r1][:, c0] * (1 - fx) + height[r1][:, c1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)

"""Procedural height fields generated in numpy: the demo's brick-and-rivet map.

Heights are float32 in 0..1 (times the material's height scale gives metres), row 0 the top of the
image, and the pattern tiles: column W wraps to column 0 and row H to row 0.
"""

import numpy as np


def _smoothstep(edge0, edge1, x):
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def bricks_and_rivets(size=512, rows=8, bricks_per_row=4, mortar=0.06, bevel=0.06,
                      rivet_radius=0.18, rivet_height=0.35):
    """A running-bond brick wall with a domed rivet in the middle of every other brick.

    `mortar` and `bevel` are fractions of a brick's height; the brick face sits at 0.6, mortar at 0,
    a rivet adds up to `rivet_height` on top. Returns an (size, size) float32 array.
    """
    if size < 1 or rows < 1 or bricks_per_row < 1:
        raise ValueError("size, rows and bricks_per_row must be positive")
    coords = (np.arange(size, dtype=np.float64) + 0.5) / size
    v = coords[:, None] * rows                    # brick rows, 0..rows top to bottom
    row_index = np.floor(v)
    u = coords[None, :] * bricks_per_row + 0.5 * (row_index % 2)  # every other row shifted by half a brick
    fv = v - row_index
    fu = u - np.floor(u)
    aspect = rows / bricks_per_row                # a brick's width in units of its height
    # Distance to the nearest brick edge, in units of brick height.
    edge = np.minimum(np.minimum(fv, 1.0 - fv), np.minimum(fu, 1.0 - fu) / aspect)
    face = 0.6 * _smoothstep(mortar * 0.5, mortar * 0.5 + bevel, edge)
    brick_id = row_index * bricks_per_row + np.floor(u) % bricks_per_row
    rivet_r = np.hypot((fu - 0.5) / aspect, fv - 0.5) / rivet_radius
    dome = np.sqrt(np.clip(1.0 - rivet_r * rivet_r, 0.0, None)) * rivet_height
    height = face + np.where(brick_id % 2 == 0, dome, 0.0)
    return height.astype(np.float32)

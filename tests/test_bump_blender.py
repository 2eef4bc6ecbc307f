"""bake.bump (Blinn 1978) against the shading normal of Cycles' Bump node, baked in tangent space on a plane, a
stretched plane and a UV sphere.

The Bump node (Strength 1, Distance 1, height in metres) is baked by `blender.cycles_bake` at 128² with one
sample and Cubic interpolation. Blinn's normals are computed in object space by `bump_normals` and put in the
bake's tangent space with `object_to_tangent` on `mikktspace` frames (the frames Blender's tangent-space bake
converts with; tests/test_spaces_blender.py pins that conversion to ~0.003 degrees).

The stretched plane (2 m x 0.5 m under the unit UV square) is where "offset in world units" (Blinn, the Bump
node) and "offset in texture units" differ: a tangent-space normal built from the height's slopes per UV unit,
(-dh/du, -dh/dv, 1), treats the UV square as if it were 1 m x 1 m.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bumplab.bake.bump import bump_normals  # noqa: E402
from bumplab.bake.metrics import angle_between_deg  # noqa: E402
from bumplab.bake.normals import height_to_normal  # noqa: E402
from bumplab.bake.spaces import object_to_tangent, rasterize_uv, texel_frames  # noqa: E402
from bumplab.bake.tangents import mikktspace  # noqa: E402
from bumplab.blender.cycles_bake import bake_tangent_normals  # noqa: E402
from bumplab.blender.tangents import mesh_arrays  # noqa: E402

import tangent_corpus as corpus  # noqa: E402

SIZE = 128


def plane(size_x, size_y):
    """One flat quad of size_x x size_y metres with the unit UV square on it."""
    verts, faces, uvs = corpus.grid_arrays(1, size=1.0)
    verts = [(x * size_x, y * size_y, 0.0) for x, y, _ in verts]
    return corpus.link(corpus.mesh_from_arrays("plane", verts, faces, uvs, smooth=False))


# name: (builder, height scale in metres)
CASES = {
    "plane": (lambda: plane(1.0, 1.0), 0.03),
    "stretched_plane": (lambda: plane(2.0, 0.5), 0.03),
    "uv_sphere": (corpus.uv_sphere, 0.02),
}


def frames_of(obj):
    arrays = mesh_arrays(obj.data)
    tangents, signs = mikktspace(**arrays)
    raster = rasterize_uv(arrays["positions"], arrays["corner_verts"], arrays["face_offsets"],
                          arrays["corner_uvs"], (SIZE, SIZE), corner_tris=arrays["corner_tris"])
    return texel_frames(raster, arrays["corner_normals"], tangents, signs)


def height_map():
    """0..1, tiling, slopes in every direction: two sinusoids."""
    i, j = np.mgrid[0:SIZE, 0:SIZE] / SIZE
    height = 0.5 + 0.25 * np.sin(2 * np.pi * 3 * j) * np.cos(2 * np.pi * 2 * i) + 0.2 * np.sin(2 * np.pi * (i + 2 * j))
    return height.astype(np.float32)


def errors(ours, cycles, frames):
    angles = angle_between_deg(ours, cycles)[frames.inside]
    return angles.mean(), np.percentile(angles, 95)


def bake_case(name):
    build, scale = CASES[name]
    obj = build()
    frames = frames_of(obj)
    height = height_map()
    cycles = bake_tangent_normals(obj, height, scale)
    blinn = object_to_tangent(bump_normals(height, frames, scale=scale), frames)
    texture_units = height_to_normal(height, texel_size=(1.0 / SIZE, 1.0 / SIZE), scale=scale)
    flat = np.broadcast_to(np.float32([0.0, 0.0, 1.0]), cycles.shape)
    return {"blinn": errors(blinn, cycles, frames), "texture_units": errors(texture_units, cycles, frames),
            "flat": errors(flat, cycles, frames)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_blinn_matches_the_bump_node(blender, name):
    measured = bake_case(name)
    mean, p95 = measured["blinn"]
    assert mean <= 0.1 and p95 <= 0.2, measured
    # The bump tilts the normals by degrees: agreement to a tenth of one is not the flat surface agreeing.
    assert measured["flat"][0] > 1.0, measured


def test_texture_units_agree_only_where_the_uv_square_is_a_metre_square(blender):
    square = bake_case("plane")
    assert abs(square["texture_units"][0] - square["blinn"][0]) < 1e-3, square
    stretched = bake_case("stretched_plane")
    assert stretched["texture_units"][0] > 2.0 > 20 * stretched["blinn"][0], stretched

"""The deformation scene: a smooth UV-mapped cylinder that a Simple Deform modifier bends, carrying the
brick-and-rivet height (`comparison.deformation` measures what the bend does to its normal maps).

The cylinder is 2 m long along Z and 0.25 m in radius, centred on its origin, `around` x `along` quads, open at
both ends; u runs around it (one seam), v along it. The modifier bends about the X axis through the origin, so a
bend of A degrees turns the ends by +-A/2 and stretches the outer side; it is made switched off, at 0 degrees.
"""

import bpy
import numpy as np

from .. import compat
from .plan import height_image

RADIUS = 0.25
LENGTH = 2.0
HEIGHT_SCALE = 0.03  # metres for a height value of 1
MODIFIER = "BumpLab Bend"


def cylinder_mesh(name, around=48, along=48, radius=RADIUS, length=LENGTH):
    """The cylinder's mesh: vertices on `along + 1` rings of `around`, the seam's corners at u = 0 and u = 1."""
    angle = 2.0 * np.pi * np.arange(around) / around
    z = length * (np.arange(along + 1) / along - 0.5)
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    verts = np.concatenate([np.column_stack([ring, np.full(around, zi)]) for zi in z])
    i, j = np.meshgrid(np.arange(along), np.arange(around), indexing="ij")
    i, j = i.ravel(), j.ravel()
    nxt = (j + 1) % around
    # Counter-clockwise seen from outside: the normals point outwards.
    faces = np.stack([i * around + j, i * around + nxt, (i + 1) * around + nxt, (i + 1) * around + j], axis=1)
    uvs = np.stack([np.stack([j, j + 1, j + 1, j], axis=1) / around,
                    np.stack([i, i, i + 1, i + 1], axis=1) / along], axis=2)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.tolist(), [], faces.tolist())
    layer = mesh.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", uvs.reshape(-1).astype(np.float32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(faces), bool))
    mesh.update()
    return mesh


def build(scene, *, height_size=256, height_scale=HEIGHT_SCALE):
    """The cylinder (with a Principled material and the bend modifier, off) in `scene`; returns (cylinder,
    modifier, height image). Sets the scene's BumpLab height image and scale when BumpLab is registered."""
    obj = bpy.data.objects.new("BumpLab Cylinder", cylinder_mesh("BumpLab Cylinder"))
    scene.collection.objects.link(obj)
    obj.data.materials.append(compat.new_node_material("BumpLab Cylinder"))
    bend = obj.modifiers.new(MODIFIER, 'SIMPLE_DEFORM')
    bend.deform_method = 'BEND'
    bend.deform_axis = 'X'
    bend.angle = 0.0
    bend.show_viewport = bend.show_render = False
    image = height_image("bumplab_deformation_height", height_size)
    if hasattr(scene, "bumplab"):
        scene.bumplab.height_image = image
        scene.bumplab.height_scale = height_scale
    return obj, bend, image


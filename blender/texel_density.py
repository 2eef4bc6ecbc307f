"""Texel density of a mesh object's UV layout: `bake.texel_density` on its world-space triangles."""

from ..bake.texel_density import TexelDensityError, texel_size
from ..errors import SetupError
from .mesh import check_transform, world_triangles


def texel_density(obj, uv_map, resolution=(1, 1)):
    """bake.texel_density.texel_size on the object's UV layout; SetupError when its transform flattens it (a
    scale of zero along an axis) or is not finite, and naming the mesh and UV map when the layout gives no
    texel size (NaN or infinite vertices or UVs, no area)."""
    check_transform(obj)
    try:
        return texel_size(*world_triangles(obj, uv_map), resolution)
    except TexelDensityError as error:
        raise SetupError(f"mesh '{obj.data.name}', UV map '{uv_map}': {error}") from None


def uv_per_metre(obj, uv_map):
    """(pu, pv): UV units per world metre along +u and +v (robust median over the faces)."""
    density = texel_density(obj, uv_map)
    return (1.0 / density.sx, 1.0 / density.sy)

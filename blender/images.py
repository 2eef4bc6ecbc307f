"""Image datablocks as arrays, the one conversion between Blender's pixels and BumpLab's.

Arrays follow `bake/`: float32 (H, W, C), row 0 the top of the image. Blender stores `Image.pixels` as RGBA
rows from the bottom up; every read and write here flips them. Heights are one channel (a named one, else
the luminance of R, G, B with `bake.images.LUMA_WEIGHTS`, else the first). Data written here (heights,
normals) goes into Non-Color images: the colour space is set before the pixels, because 5.x regenerates a
generated image's pixels when it changes.
"""

import bpy
import numpy as np

from ..errors import ImageDataError


def _load(image):
    # Images from files load lazily; headless nothing has drawn them yet. A packed one loads from its packed
    # data when its pixels are first touched; reload() would look for its file and complain on stdout.
    if image.packed_file is not None:
        len(image.pixels)
        return
    try:
        image.reload()
    except RuntimeError:
        pass


def read_pixels(image):
    """(H, W, C) float32 pixels of an image datablock, row 0 at the top; C is the image's channel count.
    Loads an image from a file that is not loaded yet; ImageDataError when it has no pixels."""
    if not image.has_data:
        _load(image)
    width, height = image.size
    if width == 0 or height == 0 or not image.has_data:
        raise ImageDataError(f"height image '{image.name}' has no pixels (is its file missing?)")
    channels = image.channels
    pixels = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(height, width, channels)[::-1]


def image_height(image, channel=""):
    """(H, W) float32 height of an image datablock, row 0 at the top: `channel` ('R', 'G', 'B' or 'A'), else
    the luminance of RGB, else the first channel. ImageDataError for no pixels or a missing channel."""
    pixels = read_pixels(image)
    channels = pixels.shape[2]
    if channel:
        index = "RGBA".find(channel.upper()) if len(channel) == 1 else -1
        if not 0 <= index < channels:
            raise ImageDataError(f"height image '{image.name}' has no channel '{channel}' "
                                 f"(it has {'RGBA'[:channels]})")
        return np.ascontiguousarray(pixels[..., index])
    if channels >= 3:
        from ..bake.images import LUMA_WEIGHTS  # OpenImageIO loads only when a height is read

        r, g, b = LUMA_WEIGHTS
        return np.ascontiguousarray(pixels[..., 0] * r + pixels[..., 1] * g + pixels[..., 2] * b)
    return np.ascontiguousarray(pixels[..., 0])


def new_data_image(name, width, height):
    """A new float, Non-Color image datablock without alpha."""
    image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=True, is_data=True)
    image.colorspace_settings.is_data = True
    return image


def write_pixels(image, pixels):
    """Write (H, W, C) data, row 0 at the top, into `image` (its size): one channel goes to R, G and B, three to
    RGB, four to RGBA; alpha is 1 otherwise. Sets the image Non-Color first."""
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    rows, cols, channels = pixels.shape
    if not image.colorspace_settings.is_data:
        image.colorspace_settings.is_data = True  # before the pixels: 5.x regenerates them on this change
    rgba = np.ones((rows, cols, 4), dtype=np.float32)
    if channels == 4:
        rgba[:] = pixels[::-1]
    else:
        rgba[..., :3] = pixels[::-1, :, :3]
    image.pixels.foreach_set(rgba.ravel())
    image.update()


def write_normals(image, normals):
    """Write (H, W, 3) unit normals as n * 0.5 + 0.5, what the Normal Map node decodes."""
    write_pixels(image, np.asarray(normals, dtype=np.float32) * 0.5 + 0.5)

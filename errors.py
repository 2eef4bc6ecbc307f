"""BumpLab's domain errors: one base class, `BumpLabError`, for every reason to stop that a person can act on.

Operators catch only `BumpLabError` and turn it into `self.report({'ERROR'}, str(error))`; commands print it
as one line and exit 1. The message is already phrased for the user and names what it is about (object,
material, image, file). An exception that is not a `BumpLabError` is a bug in BumpLab, not bad input.

The core's own errors (`bake.normals.NormalMapError`, `bake.texel_density.TexelDensityError`,
`bake.metrics.MetricError`, `bake.images.ImageError`, `bake.batch.BatchError`, `bake.options.OptionError`,
`bake.spaces.SpaceError`, `bake.bump.BumpError`, `bake.parallax.ParallaxError`) subclass it too;
`bake.tangents.TangentError` not yet, so the services translate it at their boundary.

No bpy: every layer may import this module.
"""


class BumpLabError(Exception):
    """A reason to stop, phrased for the user."""


class SetupError(BumpLabError, ValueError):
    """A technique cannot be set up on an object or material; the message says why and names it."""


class UVMapError(SetupError):
    """A mesh has no UV map, or not the one asked for."""


class ImageDataError(BumpLabError, ValueError):
    """An image datablock has no pixels (its file is missing) or not the channel asked for."""


class BakeError(BumpLabError):
    """A normal map cannot be baked or saved."""


class CyclesBakeError(BakeError, RuntimeError):
    """The Cycles bake could not run (no mesh, no UV map, Cycles missing or the bake failed)."""


class PlanError(BumpLabError, ValueError):
    """The scene cannot be planned (no camera, no height image); the message says why."""


class CompareError(BumpLabError, ValueError):
    """The comparison cannot run or its report cannot be written."""


class SourceError(BumpLabError, ValueError):
    """A height image with no pixels on disk or packed in the file."""


class OutputError(BumpLabError, OSError):
    """A file BumpLab writes (a generated height map, a report) could not be written."""

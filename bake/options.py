"""The bake options, each declared once: what it means, its default and the values it accepts (pure Python).

Contract
--------
* One rule for every option, wherever it is given (``height_to_normal`` and the rest of the core, the
  ``bumplab bake`` command line, job files, and the Blender operators' property declarations, which read
  ``minimum``, ``maximum``, ``default`` and ``description`` from here): a value outside the option's range,
  or of the wrong kind, is refused with the valid range; nothing is clamped, rounded or converted silently.
* ``check(value)`` returns the canonical value (a ``float``, ``int``, ``bool``, lower-case choice or ``str``)
  or raises ``OptionError``, whose message names the option and the range and quotes the value:
  ``scale must be a number from -1e+06 to 1e+06 (metres), got 1e+308``. Callers prefix where the value came
  from (a job file entry) or spell the option as their users do (``--scale``) with ``OptionError.describe``.
* Numbers are real numbers (Python or numpy); ``True``/``False`` and strings are not numbers (a job file's
  ``scale = true`` is refused, not read as 1.0). NaN and infinities are outside every range.
* Ranges are chosen so that every value inside is computed exactly as the contract of the function using it
  says (no overflow to infinity or NaN on the way: ``bake.normals`` multiplies height differences by
  ``scale / texel`` at most 1e15), and wide enough for any real surface: texels from a nanometre to
  1000 km, a height value of 1 up to 1000 km high or deep.

Each option has the ``key`` it has in Python calls, job files and metadata, and the ``flag`` of the command line.
"""

import math
import numbers
import string
from dataclasses import dataclass

from ..errors import BumpLabError


class OptionError(BumpLabError, ValueError):
    """A value an option does not accept. ``option`` is the declaration, ``reason`` what is wrong."""

    def __init__(self, option, reason):
        self.option = option
        self.reason = reason
        super().__init__(self.describe(option.key))

    def describe(self, name):
        """The message with the option spelled ``name`` (e.g. its command-line flag)."""
        return f"{name} {self.reason}"


@dataclass(frozen=True)
class Option:
    """What every option has: its ``key`` (Python calls, job files, metadata), its command-line ``flag``, a
    ``description`` (also for Blender property declarations) and its ``default`` (None: chosen elsewhere)."""

    key: str
    flag: str
    description: str
    default: object

    def refuse(self, value, detail=""):
        raise OptionError(self, f"must be {self.valid}, got {value!r}{detail}")


@dataclass(frozen=True)
class Number(Option):
    """A real number in ``[minimum, maximum]``."""

    minimum: float = -math.inf
    maximum: float = math.inf
    unit: str = ""

    @property
    def valid(self):
        unit = f" ({self.unit})" if self.unit else ""
        sign = "positive " if self.minimum > 0 else ""
        return f"a {sign}number from {self.minimum:g} to {self.maximum:g}{unit}"

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            self.refuse(value)
        number = float(value)
        if not (math.isfinite(number) and self.minimum <= number <= self.maximum):
            self.refuse(number)
        return number


@dataclass(frozen=True)
class Integer(Option):
    """A whole number in ``[minimum, maximum]``."""

    minimum: int = 0
    maximum: int = 0

    @property
    def valid(self):
        return f"a whole number from {self.minimum} to {self.maximum}"

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            self.refuse(value)
        if not self.minimum <= int(value) <= self.maximum:
            self.refuse(int(value))
        return int(value)


@dataclass(frozen=True)
class Choice(Option):
    """One of ``choices``, matched without regard to case; returned as spelled in ``choices``."""

    choices: tuple = ()

    @property
    def valid(self):
        return f"one of {', '.join(self.choices)}"

    def check(self, value):
        # Integers are accepted as their digits: a job file's `depth = 16` means "16".
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            value = str(value)
        if isinstance(value, str):
            for choice in self.choices:
                if value.lower() == choice.lower():
                    return choice
        self.refuse(value)


@dataclass(frozen=True)
class Flag(Option):
    """``True`` or ``False``, nothing else (no 0/1, no strings)."""

    valid = "true or false"

    def check(self, value):
        if not isinstance(value, bool):
            self.refuse(value)
        return value


@dataclass(frozen=True)
class Text(Option):
    """A non-empty string without NUL characters (a channel name, a path)."""

    valid: str = "a non-empty name"

    def check(self, value):
        if not isinstance(value, str) or not value or "\0" in value:
            self.refuse(value)
        return value


@dataclass(frozen=True)
class NamePattern(Option):
    """An output file name pattern: literal text and the fields in ``fields``, plain (``{stem}``: no attribute,
    index, conversion or format spec), with at least one field so that every source gets its own name."""

    fields: tuple = ()

    @property
    def valid(self):
        return f"a file name pattern using only {', '.join('{' + f + '}' for f in self.fields)}"

    def check(self, value):
        if not isinstance(value, str) or not value or "\0" in value:
            self.refuse(value)
        try:
            parts = list(string.Formatter().parse(value))
        except ValueError as exc:
            self.refuse(value, f" ({exc})")
        used = [(field, conversion, spec) for _, field, spec, conversion in parts if field is not None]
        for field, conversion, spec in used:
            if field not in self.fields or conversion or spec:
                shown = "{" + field + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}"
                self.refuse(value, f" (unknown field {shown})")
        if not used:
            self.refuse(value, " (no field: every map would get one name)")
        return value


FILTER = Choice(
    key="filter", flag="--filter", description="Derivative filter that turns heights into slopes",
    default="sobel", choices=("central", "prewitt", "sobel", "scharr", "sobel5", "spectral"))
SCALE = Number(
    key="scale", flag="--scale",
    description="Height in metres of a height value of 1 (negative: a value of 1 is that deep; 0 bakes a flat map)",
    default=0.02, minimum=-1e6, maximum=1e6, unit="metres")
TEXEL_SIZE = Number(
    key="texel_size", flag="--texel-size", description="World size of one texel along u (and v), in metres",
    default=None, minimum=1e-9, maximum=1e6, unit="metres")
CONVENTION = Choice(
    key="convention", flag="--convention",
    description="Green channel: opengl (Y+, Blender, glTF) or directx (Y-)",
    default="opengl", choices=("opengl", "directx"))
WRAP = Flag(
    key="wrap", flag="--no-wrap", description="Treat the height map as tiling; off clamps at the border",
    default=True)
DEPTH = Choice(
    key="depth", flag="--depth",
    description="8/16-bit integer (PNG/TIFF, n*0.5+0.5) or half/float EXR (raw normals); none: from the name",
    default=None, choices=("8", "16", "half", "float"))
CHANNEL = Text(
    key="channel", flag="--channel", description="Channel holding the height; none uses luminance",
    default=None)
JOBS = Integer(
    key="jobs", flag="--jobs", description="Parallel worker processes", default=None, minimum=1, maximum=256)
OUTPUT = Text(
    key="output", flag="-o", description="Output file for one input image, or a folder", default=None,
    valid="a non-empty path")
NAME = NamePattern(
    key="name", flag="--name",
    description="Output name in a folder: {stem}, {name} (the source's file name), {ext} (.png or .exr)",
    default="{stem}_normal{ext}", fields=("stem", "name", "ext"))

# The options that shape a baked map, in the order metadata records them.
MAP_OPTIONS = (FILTER, SCALE, TEXEL_SIZE, CONVENTION, WRAP, DEPTH, CHANNEL)

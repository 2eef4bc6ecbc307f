"""bake.options: one rule per option, and the core, the command line and job files all apply it (no bpy)."""

import math

import numpy as np
import pytest

from bumplab.bake import batch, images, normals, options
from bumplab.bake.options import OptionError


def test_the_declared_ranges():
    # The README's table and test_normals' range corners say these numbers.
    assert (options.SCALE.minimum, options.SCALE.maximum, options.SCALE.default) == (-1e6, 1e6, 0.02)
    assert (options.TEXEL_SIZE.minimum, options.TEXEL_SIZE.maximum) == (1e-9, 1e6)
    assert (options.JOBS.minimum, options.JOBS.maximum) == (1, 256)
    assert options.NAME.fields == ("stem", "name", "ext")


@pytest.mark.parametrize("value", [True, False, "0.02", None, [0.02], math.nan, math.inf, -math.inf, 1e308, -2e6])
def test_a_number_is_a_finite_real_in_range_and_nothing_else(value):
    with pytest.raises(OptionError, match=r"^scale must be a number from -1e\+06 to 1e\+06 \(metres\), got "):
        options.SCALE.check(value)


@pytest.mark.parametrize("value, expected", [(0.02, 0.02), (0, 0.0), (-3, -3.0), (np.float32(0.5), 0.5),
                                             (1e6, 1e6), (-1e6, -1e6)])
def test_numbers_in_range_come_back_as_floats(value, expected):
    got = options.SCALE.check(value)
    assert got == expected and type(got) is float


def test_integers_choices_flags_and_text():
    assert options.JOBS.check(np.int64(3)) == 3
    for bad in (0, 257, 2.0, True, "2"):
        with pytest.raises(OptionError, match="jobs must be a whole number from 1 to 256"):
            options.JOBS.check(bad)
    assert options.FILTER.check("SoBeL") == "sobel"
    assert options.DEPTH.check(16) == "16" and options.DEPTH.check("HALF") == "half"
    for bad in (True, 12, "sobel7", None):
        with pytest.raises(OptionError, match="must be one of"):
            options.FILTER.check(bad) if bad != 12 else options.DEPTH.check(bad)
    assert options.WRAP.check(False) is False
    for bad in (0, 1, "false", None):
        with pytest.raises(OptionError, match="wrap must be true or false"):
            options.WRAP.check(bad)
    assert options.CHANNEL.check("K") == "K"
    for bad in ("", 3, "R\0"):
        with pytest.raises(OptionError, match="channel must be a non-empty name"):
            options.CHANNEL.check(bad)
    with pytest.raises(OptionError, match="output must be a non-empty path, got ''"):
        options.OUTPUT.check("")


@pytest.mark.parametrize("pattern", ["{stem}_normal{ext}", "{name}.exr", "maps/{stem}{ext}", "n_{stem}_{stem}.png"])
def test_name_patterns_with_the_documented_fields(pattern):
    assert options.NAME.check(pattern) == pattern


@pytest.mark.parametrize("pattern, why", [
    ("{stem.__class__}{ext}", "unknown field {stem.__class__}"),  # wrote a file named "<class 'str'>.png"
    ("{stem[0]}{ext}", "unknown field {stem[0]}"),
    ("{stem!r}{ext}", "unknown field {stem!r}"),
    ("{stem:>20}{ext}", "unknown field {stem:>20}"),
    ("{0}{ext}", "unknown field {0}"),
    ("{}{ext}", "unknown field {}"),
    ("{height}{ext}", "unknown field {height}"),
    ("normal.png", "no field"),
    ("{stem", "expected '}'"),
    ("", ""),
])
def test_name_patterns_with_any_other_field_are_refused(pattern, why):
    with pytest.raises(OptionError, match="name must be a file name pattern using only {stem}, {name}, {ext}") as info:
        options.NAME.check(pattern)
    assert why in str(info.value)


def test_an_option_is_spelled_as_its_users_know_it():
    with pytest.raises(OptionError) as info:
        options.TEXEL_SIZE.check(0)
    assert info.value.describe("--texel-size").startswith("--texel-size must be a positive number from 1e-09")
    with pytest.raises(batch.BatchError, match=r"^--scale must be a number from"):
        batch.canonical_options({"scale": 1e308})
    with pytest.raises(batch.BatchError, match=r"^job.toml: inputs\[0\]: scale must be a number from"):
        batch.canonical_options({"scale": 1e308}, "job.toml: inputs[0]")


def test_the_core_and_the_batch_use_the_declared_choices():
    assert normals.FILTERS == options.FILTER.choices
    assert normals.CONVENTIONS == tuple(c.upper() for c in options.CONVENTION.choices)
    assert images.DEPTHS == batch.DEPTHS == options.DEPTH.choices
    assert batch.DEFAULTS == {o.key: o.default for o in options.MAP_OPTIONS}


@pytest.mark.parametrize("option, just_outside", [(options.SCALE, (-1.0000001e6, 1.0000001e6)),
                                                  (options.TEXEL_SIZE, (0.99999e-9, 1.0000001e6))])
def test_the_core_and_the_batch_refuse_exactly_outside_the_range(option, just_outside):
    height = np.zeros((4, 4))

    def core(value):
        if option is options.SCALE:
            return normals.height_to_normal(height, scale=value)
        return normals.height_to_normal(height, texel_size=(value, value))

    for value in (option.minimum, option.maximum):
        core(value)
        batch.canonical_options({option.key: value})
    for value in just_outside:
        with pytest.raises(normals.NormalMapError, match=f"{option.key} must be"):
            core(value)
        with pytest.raises(batch.BatchError, match=f"{option.flag} must be"):
            batch.canonical_options({option.key: value})

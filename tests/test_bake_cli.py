"""`bumplab bake`: the command module called in-process and in a subprocess (no bpy)."""

import argparse
import os
import subprocess
import sys

import numpy as np
import pytest

from bumplab.bake.images import read_image, read_metadata, write_image
from bumplab.bake.normals import height_to_normal
from bumplab.commands import bake


def run_bake(*argv):
    parser = argparse.ArgumentParser(prog="bumplab bake")
    bake.add_arguments(parser)
    return bake.run(parser.parse_args([str(a) for a in argv]))


def height_file(path, seed=0, shape=(24, 32), depth="16", channels=1):
    rng = np.random.default_rng(seed)
    data = rng.random(shape + (channels,)).astype(np.float32)
    write_image(path, data, depth=depth)
    return data


def test_one_input_to_a_file(tmp_path, capsys):
    source = tmp_path / "h.png"
    height_file(source)
    out = tmp_path / "n.png"
    assert run_bake(source, "-o", out, "--filter", "central", "--scale", "0.05") == 0
    assert str(out) in capsys.readouterr().out
    normals = read_image(out) * 2 - 1
    expected = height_to_normal(read_image(source)[:, :, 0], (1 / 32, 1 / 24), 0.05, "central")
    np.testing.assert_allclose(normals, expected, atol=1.5 / 65535 * 2)
    meta = read_metadata(out)
    assert meta["filter"] == "central" and meta["scale"] == 0.05
    assert meta["texel_size"] == [1 / 32, 1 / 24] and meta["encoding"] == "n*0.5+0.5"
    assert meta["source"] == "h.png" and meta["wrap"] is True


def test_many_inputs_to_a_folder(tmp_path):
    sources = [tmp_path / f"h{k}.png" for k in range(3)]
    for k, source in enumerate(sources):
        height_file(source, seed=k)
    out = tmp_path / "maps"
    assert run_bake(*sources, "-o", out, "--depth", "8") == 0
    assert sorted(os.listdir(out)) == ["h0_normal.png", "h1_normal.png", "h2_normal.png"]


def test_exr_output_holds_raw_normals(tmp_path):
    source = tmp_path / "h.exr"
    height_file(source, depth="float")
    out = tmp_path / "n.exr"
    assert run_bake(source, "-o", out, "--texel-size", "0.01", "--scale", "0.02", "--filter", "scharr") == 0
    expected = height_to_normal(read_image(source)[:, :, 0], (0.01, 0.01), 0.02, "scharr")
    np.testing.assert_allclose(read_image(out), expected, atol=1e-3)  # half precision
    assert read_metadata(out)["encoding"] == "raw"


def test_two_texel_sizes_and_directx_and_clamp(tmp_path):
    source = tmp_path / "h.exr"
    height_file(source, depth="float")
    out = tmp_path / "n.exr"
    assert run_bake(source, "-o", out, "--texel-size", "0.01", "0.03", "--convention", "directx",
                    "--no-wrap", "--depth", "float", "--filter", "sobel5") == 0
    expected = height_to_normal(read_image(source)[:, :, 0], (0.01, 0.03), 0.02, "sobel5",
                                wrap=False, convention="DIRECTX")
    np.testing.assert_array_equal(read_image(out), expected)


def test_channel_selects_the_height(tmp_path):
    source = tmp_path / "rgb.exr"
    data = height_file(source, depth="float", channels=3)
    out = tmp_path / "n.exr"
    assert run_bake(source, "-o", out, "--channel", "B", "--depth", "float") == 0
    expected = height_to_normal(data[:, :, 2], (1 / 32, 1 / 24), 0.02, "sobel")
    np.testing.assert_array_equal(read_image(out), expected)


def test_missing_channel_fails_naming_file_and_channel(tmp_path, capsys):
    source = tmp_path / "rgb.png"
    height_file(source, channels=3)
    assert run_bake(source, "-o", tmp_path / "n.png", "--channel", "Z") == 1
    err = capsys.readouterr().err
    assert str(source) in err and "'Z'" in err
    assert not (tmp_path / "n.png").exists()


def test_corrupt_input_fails_but_the_others_are_written(tmp_path, capsys):
    good = tmp_path / "good.png"
    height_file(good)
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"x" * 100)
    out = tmp_path / "maps"
    assert run_bake(good, broken, "-o", out) == 1
    captured = capsys.readouterr()
    assert str(broken) in captured.err
    assert captured.out.splitlines()[-1] == "1 baked, 0 skipped, 1 failed"
    assert os.listdir(out) == ["good_normal.png"]


def test_nan_height_fails_and_writes_nothing(tmp_path, capsys):
    source = tmp_path / "nan.exr"
    data = np.zeros((8, 8, 1), np.float32)
    data[3, 5] = np.nan
    write_image(source, data, depth="float")
    assert run_bake(source, "-o", tmp_path / "n.exr") == 1
    err = capsys.readouterr().err
    assert str(source) in err and "NaN" in err
    assert sorted(os.listdir(tmp_path)) == ["nan.exr"]


@pytest.mark.parametrize(
    "extra, output, match",
    [
        (["--filter", "spectral", "--no-wrap"], "n.png", "tiling"),
        (["--depth", "half"], "n.png", "needs an .exr"),
        (["--depth", "8"], "n.exr", "needs a .png"),
        (["--texel-size", "0"], "n.png", "positive"),
        (["--texel-size", "1", "2", "3"], "n.png", "one or two"),
    ],
)
def test_bad_arguments_exit_2(tmp_path, capsys, extra, output, match):
    source = tmp_path / "h.png"
    height_file(source)
    assert run_bake(source, "-o", tmp_path / output, *extra) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / output).exists()


def test_output_must_not_overwrite_input(tmp_path, capsys):
    source = tmp_path / "h.png"
    height_file(source)
    before = source.read_bytes()
    assert run_bake(source, "-o", source) == 2
    assert "overwrite its input" in capsys.readouterr().err
    assert source.read_bytes() == before


def test_runs_without_bpy(tmp_path):
    # The command must work where Blender cannot even be imported.
    source = tmp_path / "h.png"
    height_file(source)
    out = tmp_path / "n.png"
    script = (
        "import sys, argparse\n"
        "for name in ('bpy', 'bmesh', 'mathutils'): sys.modules[name] = None\n"
        "from bumplab.commands import bake\n"
        "p = argparse.ArgumentParser(); bake.add_arguments(p)\n"
        f"code = bake.run(p.parse_args([{str(source)!r}, '-o', {str(out)!r}]))\n"
        "sys.exit(code)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.exists()


def test_bumplab_bake_command_line(tmp_path):
    source = tmp_path / "h.png"
    height_file(source)
    out = tmp_path / "n.png"
    script = "import sys; from bumplab.cli import main; sys.exit(main())"
    done = subprocess.run([sys.executable, "-c", script, "bake", str(source), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.exists()


def test_a_truncated_png_fails_in_one_line(tmp_path):
    # OIIO's reason held three lines, after libpng's own "libpng error: ..." on stderr.
    source = tmp_path / "h.png"
    height_file(source, shape=(64, 64))
    data = source.read_bytes()
    source.write_bytes(data[: len(data) // 2])
    script = "import sys; from bumplab.cli import main; sys.exit(main())"
    done = subprocess.run([sys.executable, "-c", script, "bake", str(source), "-o", str(tmp_path / "n.png")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr == f"bumplab bake: {source}: truncated PNG (the file ends inside its IDAT chunk)\n"


# --- one rule per option (bake.options), refused with the valid range before anything is written ------------

@pytest.mark.parametrize("extra, message", [
    # Both wrote an all-black map (every normal NaN, stored as 0) and exited 0.
    (["--scale", "1e308"], "--scale must be a number from -1e+06 to 1e+06 (metres), got 1e+308"),
    (["--texel-size", "1e-320"], "--texel-size must be a positive number from 1e-09 to 1e+06 (metres), got 1e-320"),
    (["--scale", "nan"], "--scale must be a number from -1e+06 to 1e+06 (metres), got nan"),
    (["--scale=-inf"], "--scale must be a number from -1e+06 to 1e+06 (metres), got -inf"),
    (["--texel-size", "0.01", "-0.01"], "--texel-size must be a positive number from 1e-09 to 1e+06 (metres), "
                                        "got -0.01"),
    (["--texel-size", "0"], "--texel-size must be a positive number from 1e-09 to 1e+06 (metres), got 0.0"),
    (["--jobs", "0"], "--jobs must be a whole number from 1 to 256, got 0"),
    (["--jobs", "-3"], "--jobs must be a whole number from 1 to 256, got -3"),
    (["--jobs", "100000"], "--jobs must be a whole number from 1 to 256, got 100000"),
    (["--channel", ""], "--channel must be a non-empty name, got ''"),
])
def test_out_of_range_options_are_refused_with_the_valid_range(tmp_path, capsys, extra, message):
    source = tmp_path / "h.png"
    height_file(source)
    assert run_bake(source, "-o", tmp_path / "n.png", *extra) == 2
    assert capsys.readouterr().err == f"bumplab bake: {message}\n"
    assert sorted(os.listdir(tmp_path)) == ["h.png"]


def test_an_empty_output_is_refused_not_the_current_folder(tmp_path, monkeypatch, capsys):
    # `-o ""` wrote into the current folder.
    source = tmp_path / "in" / "h.png"
    source.parent.mkdir()
    height_file(source)
    monkeypatch.chdir(tmp_path)
    assert run_bake(source, "-o", "") == 2
    assert capsys.readouterr().err == "bumplab bake: -o must be a non-empty path, got ''\n"
    assert sorted(os.listdir(tmp_path)) == ["in"] and os.listdir(tmp_path / "in") == ["h.png"]


def test_a_negative_scale_inverts_the_height_and_zero_bakes_flat(tmp_path):
    source = tmp_path / "h.exr"
    data = height_file(source, depth="float")
    assert run_bake(source, "-o", tmp_path / "down.exr", "--scale", "-0.05", "--depth", "float") == 0
    np.testing.assert_array_equal(read_image(tmp_path / "down.exr"),
                                  height_to_normal(-data[:, :, 0], (1 / 32, 1 / 24), 0.05, "sobel"))
    assert run_bake(source, "-o", tmp_path / "flat.exr", "--scale", "0", "--depth", "float") == 0
    assert np.all(read_image(tmp_path / "flat.exr") == [0, 0, 1])


@pytest.mark.parametrize("argv", [["--jobs", "x"], ["--scale", "abc"], ["--depth", "12"], ["--bogus"],
                                  ["--texel-size"]])
def test_bad_arguments_exit_2_from_the_command(tmp_path, argv):
    source = tmp_path / "h.png"
    height_file(source)
    script = "import sys; from bumplab.cli import main; sys.exit(main())"
    done = subprocess.run([sys.executable, "-c", script, "bake", str(source), "-o", str(tmp_path / "n.png"), *argv],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "error:" in done.stderr
    assert sorted(os.listdir(tmp_path)) == ["h.png"]

"""Hostile input to `bumplab compare`, `plan`, `tangents`, `demo` and `bake --blend`: one line on stderr, the
exit status of `commands.arguments` (2 for a bad argument, 1 for a failure), nothing written or changed
(issue 11, items 7 and 9 and the commands' tracebacks). Each test is named after what went wrong before.
"""

import os
import subprocess
from contextlib import contextmanager

import numpy as np
import pytest

from bumplab import cli


def _run(capfd, *argv):
    """(exit status, stdout, stderr) of `bumplab ARGV` run in this process; argparse's own errors exit too."""
    capfd.readouterr()
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as exit_:
        status = exit_.code
    out, err = capfd.readouterr()
    return status, out, err


def _one_line(err, command):
    """The one line `bumplab COMMAND: ...` the command printed (Blender's own log may come before it)."""
    assert "Traceback" not in err, err
    ours = [line for line in err.splitlines() if line.startswith(f"bumplab {command}:")]
    assert len(ours) == 1, err
    return ours[0]


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "junk.blend").write_text("not a blend file")
    return tmp_path


BAD_ARGUMENTS = [
    ("compare", ["--out", ""], "--out must name a folder"),
    ("compare", ["--out", "{tmp}/a_file"], "a_file is a file, not a folder"),
    ("compare", ["--out", "{tmp}/a_file/sub"], "a_file is a file, not a folder"),
    ("compare", ["--samples", "0", "--out", "{tmp}/out"], "--samples must be a whole number from 1 to 4096, got 0"),
    ("compare", ["--resolution", "0", "-5", "--out", "{tmp}/out"], "--resolution must be a whole number from 16 to 4096"),
    ("compare", ["--max-level", "6", "--out", "{tmp}/out"], "--max-level must be above the start level 6"),
    ("compare", ["--max-level", "2", "--out", "{tmp}/out"], "--max-level must be above the start level 6"),
    ("compare", ["{tmp}/missing.blend", "--out", "{tmp}/out"], "missing.blend: no such file"),
    ("compare", ["--techniques", "BLUR", "--out", "{tmp}/out"], "unknown technique(s) BLUR"),
    ("plan", ["{tmp}/junk.blend", "--budget-px", "nan"], "--budget-px must be a positive number from 0.01 to 1000 (px), got nan"),
    ("plan", ["{tmp}/junk.blend", "--budget-px", "0"], "--budget-px must be a positive number from 0.01 to 1000 (px), got 0.0"),
    ("plan", ["{tmp}/junk.blend", "--budget-px", "inf"], "--budget-px must be a positive number from 0.01 to 1000 (px), got inf"),
    ("plan", ["{tmp}/missing.blend"], "missing.blend: no such file"),
    ("tangents", ["{tmp}/missing.blend"], "missing.blend: no such file"),
    ("demo", ["--map-size", "0", "--out", "{tmp}/out"], "--map-size must be a whole number from 16 to 8192, got 0"),
    ("demo", ["--samples", "0", "--out", "{tmp}/out"], "--samples must be a whole number from 1 to 4096, got 0"),
    ("demo", ["--resolution", "0", "0", "--out", "{tmp}/out"], "--resolution must be a whole number from 16 to 4096"),
    ("demo", ["--out", "{tmp}/a_file"], "a_file is a file, not a folder"),
]


@pytest.mark.parametrize("command, argv, message", BAD_ARGUMENTS)
def test_a_bad_argument_ran_anyway_crashed_or_exited_1(blender, paths, capfd, command, argv, message):
    """Before: `compare --out FILE` and `demo --map-size 0` were tracebacks, `compare --out ''` compared into
    the current folder, `--samples 0` rendered at 16, `--max-level 6` raised UnboundLocalError, `plan` exited 1."""
    before = sorted(p.name for p in paths.iterdir())
    status, out, err = _run(capfd, command, *[a.format(tmp=paths) for a in argv])
    assert status == 2, err
    assert message in _one_line(err, command)
    assert sorted(p.name for p in paths.iterdir()) == before  # nothing made, not even the output folder


@pytest.mark.parametrize("command", ["compare", "plan", "tangents"])
def test_a_file_that_is_not_a_blend_was_a_traceback_or_two_lines(blender, paths, capfd, command):
    argv = [paths / "junk.blend"] + (["--out", paths / "out"] if command == "compare" else [])
    status, _out, err = _run(capfd, command, *argv)
    assert status == 1
    assert "junk.blend: cannot open" in _one_line(err, command)
    assert len(err.strip().splitlines()) == 1, err  # Blender's own report of the same error is held back


def test_the_reference_search_with_no_level_above_the_start_raised_unbound_local_error(addon, tmp_path):
    """Item 7, in the service too (the sidebar and Python reach it without the command's check)."""
    from bumplab.commands import compare as compare_command
    from bumplab.comparison import runner
    from bumplab.errors import CompareError

    scene, obj, image, scale, cameras = compare_command._builtin_scene(tmp_path)
    comparison = runner.Comparison(scene, obj, image, scale, str(tmp_path), samples=1, resolution=(16, 16),
                                   cameras=cameras)
    for highest in (6, 5):
        with pytest.raises(CompareError, match="give a highest level above 6"):
            comparison.find_reference(6, highest)
    assert comparison.rendered == 0 and not (tmp_path / "cache").exists()


# -- files that cannot be written ---------------------------------------------------------------------------------

@contextmanager
def read_only(path):
    """`path` (a file or folder) that this process cannot write, whoever it runs as: chmod for a user, the
    immutable flag for root (whom modes do not stop). Skips when neither takes."""
    mode = path.stat().st_mode
    immutable = os.geteuid() == 0
    if immutable:
        if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
            pytest.skip("cannot make a file read-only for root here (chattr +i)")
    else:
        path.chmod(mode & ~0o222)
    try:
        if os.access(path, os.W_OK):
            pytest.skip("the file stays writable")
        yield path
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        else:
            path.chmod(mode)


def _digest(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def plan_blend(addon, tmp_path):
    from bumplab.scenes import plan as plan_scenes

    plan_scenes.build("floor", addon.context.scene)
    path = tmp_path / "shot.blend"
    addon.ops.wm.save_as_mainfile(filepath=str(path))
    return path


@pytest.mark.parametrize("argv", [["plan", "--apply"], ["tangents", "--save"]])
def test_saving_a_read_only_blend_was_a_traceback_after_the_work(plan_blend, capfd, argv):
    command, flag = argv
    before = _digest(plan_blend)
    with read_only(plan_blend):
        status, out, err = _run(capfd, command, plan_blend, flag)
    assert status == 1, err
    assert "the file is read-only, so it cannot be saved; nothing was changed" in _one_line(err, command)
    assert out == ""  # refused before any work: nothing planned, no tangents computed
    assert _digest(plan_blend) == before


def test_compare_into_a_read_only_folder_was_a_traceback(blender, tmp_path, capfd):
    locked = tmp_path / "locked"
    locked.mkdir()
    with read_only(locked):
        status, _out, err = _run(capfd, "compare", "--out", locked / "report", "--techniques", "BUMP")
    assert status == 1, err
    assert f"cannot create the folder {locked / 'report'}" in _one_line(err, "compare")
    assert list(locked.iterdir()) == []


# -- bake --blend names the blend file and the material, not a scratch file --------------------------------------

def _packed_setup_blend(bpy, path, spoil):
    """A blend whose BUMP setup reads a packed height image, spoiled afterwards by `spoil(image)`."""
    from test_materials import _height_image, _plane, _setup

    image = _height_image(bpy, name="Rock Height")
    _plane(bpy, "Rock")
    assert _setup(bpy, technique='BUMP', height_image=image.name) == {'FINISHED'}
    spoil(image)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def _nan_pixel(image):
    pixels = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(pixels)
    pixels[0] = np.nan
    image.pixels.foreach_set(pixels)
    image.pack()


def _truncated_png(image):
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        png = os.path.join(folder, "rock.png")
        image.save(filepath=png)
        data = open(png, "rb").read()
        image.source, image.filepath = 'FILE', png
        image.pack(data=data[:len(data) // 2], data_len=len(data) // 2)
    image.reload()


@pytest.mark.parametrize("spoil, reason", [(_nan_pixel, "non-finite pixel"), (_truncated_png, "has no pixels")])
def test_a_packed_height_that_does_not_bake_was_named_by_a_deleted_scratch_path(addon, tmp_path, capfd, spoil,
                                                                               reason):
    path = tmp_path / "scene.blend"
    _packed_setup_blend(addon, path, spoil)
    status, _out, err = _run(capfd, "bake", "--blend", path, "-o", tmp_path / "maps")
    assert status == 1, err
    line = next(line for line in err.splitlines() if line.startswith("bumplab bake:"))
    assert ".bumplab-blend-" not in err
    assert str(path) in line and "image 'Rock Height'" in line and "material 'Rock'" in line and reason in line

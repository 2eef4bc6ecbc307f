"""The `bumplab` command line: the venv entry point and the same commands registered inside Blender."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bumplab import cli

VENV_BUMPLAB = Path(sys.prefix) / "bin" / "bumplab"


def test_info_reports_the_versions_in_use(capsys):
    import bpy
    import numpy
    import OpenImageIO

    from bumplab.manifest import read_manifest

    assert cli.main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["blender"] == bpy.app.version_string
    assert info["numpy"] == numpy.__version__
    assert info["openimageio"] == OpenImageIO.VERSION_STRING
    assert info["bumplab"] == read_manifest()["version"]


@pytest.mark.skipif(not VENV_BUMPLAB.exists(), reason="the venv's bumplab script is made by tools/make_venv.py")
def test_the_venv_entry_point_runs_info():
    done = subprocess.run([str(VENV_BUMPLAB), "info", "--json"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert set(json.loads(done.stdout.strip().splitlines()[-1])) >= {"blender", "numpy", "openimageio", "bumplab"}


def test_without_a_command_it_prints_help_and_fails(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_an_unknown_command_is_an_argparse_error():
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["no-such-command"])
    assert exit_info.value.code == 2


def test_every_listed_command_has_a_module_with_add_arguments_and_run():
    import importlib

    for name in cli.COMMANDS:
        module = importlib.import_module(f"bumplab.commands.{name}")
        assert callable(module.add_arguments) and callable(module.run), name


def test_blender_dispatches_the_registered_command(addon, capsys):
    """`blender -b --command bumplab info` calls what register_cli_command was given."""
    from bumplab import cli_command

    assert cli_command.is_registered()
    assert cli_command.execute(["info", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["blender"] == addon.app.version_string


def test_the_command_lives_in_blenders_registry(addon, capfd):
    # Blender warns when an id is registered twice, so a second registration proves ours is there.
    import bpy

    capfd.readouterr()
    handle = bpy.utils.register_cli_command("bumplab", lambda argv: 0)
    bpy.utils.unregister_cli_command(handle)
    assert 'duplicate command "bumplab"' in capfd.readouterr().err

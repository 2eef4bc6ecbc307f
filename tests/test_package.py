"""The extension zip: built and validated by Blender's own tool, installed through Blender's extension
system into a temporary user repository, enabled, disabled, and nothing of BumpLab left behind."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
INSTALL_SCRIPT = Path(__file__).with_name("scripts") / "install_extension.py"


def _blender_ext():
    import bpy

    tool = Path(bpy.utils.system_resource('SCRIPTS')) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    assert tool.is_file(), tool
    return tool


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist") / "bumplab.zip"
    tool = _blender_ext()
    built = subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(REPO),
                            "--output-filepath", str(out)], capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stdout + built.stderr
    validated = subprocess.run([sys.executable, str(tool), "validate", str(out)],
                               capture_output=True, text=True, timeout=300)
    assert validated.returncode == 0, validated.stdout + validated.stderr
    return out


def test_zip_holds_the_extension_and_nothing_else(extension_zip):
    names = zipfile.ZipFile(extension_zip).namelist()
    assert {"blender_manifest.toml", "__init__.py", "bake/__init__.py", "operators/__init__.py",
            "panels/__init__.py"} <= set(names)
    unwanted = [n for n in names if n.split("/")[0] in {"tests", "tools", "locks", ".ci", "out", "dist", ".git"}
                or n.startswith(".venv") or "__pycache__" in n or n.endswith(".pyc")]
    assert unwanted == []


def test_installs_enables_and_disables_cleanly(extension_zip, tmp_path):
    env = dict(os.environ, HOME=str(tmp_path))
    env.pop("BLENDER_USER_EXTENSIONS", None)
    done = subprocess.run([sys.executable, str(INSTALL_SCRIPT), str(extension_zip)], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["install"] == ["FINISHED"]
    assert report["before"]["classes"] == [] and not report["before"]["scene_property"]
    for state in ("enabled", "again"):
        assert report[state]["enabled"]
        assert "BUMPLAB_OT_build_demo_scene" in report[state]["classes"]
        assert {"BUMPLAB_PT_view3d", "BUMPLAB_PT_shader"} <= set(report[state]["classes"])
        assert report[state]["scene_property"]
    assert report["preferences_output_dir"] == "//bumplab/"
    assert report["disabled"] == {"classes": [], "scene_property": False, "handlers": [], "enabled": False}
    assert list(tmp_path.rglob("extensions/user_default/bumplab/blender_manifest.toml"))

"""`bake/` is the pure numpy/OpenImageIO layer: no module in it may import Blender."""

import ast
import subprocess
import sys
from pathlib import Path

BAKE = Path(__file__).resolve().parent.parent / "bake"
BLENDER_MODULES = {"bpy", "bmesh", "mathutils", "bpy_extras", "gpu", "bl_math", "idprop"}


def _imported_roots(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def test_no_bake_module_names_a_blender_module():
    offenders = {str(path.relative_to(BAKE)): sorted(set(_imported_roots(path)) & BLENDER_MODULES)
                 for path in sorted(BAKE.rglob("*.py"))}
    assert {name: mods for name, mods in offenders.items() if mods} == {}


def test_every_bake_module_imports_with_bpy_blocked():
    modules = sorted(f"bumplab.bake.{p.stem}" for p in BAKE.glob("*.py") if p.stem != "__init__")
    assert modules, "bake/ has no modules"
    script = ("import sys\n"
              "for name in ('bpy', 'bmesh', 'mathutils'): sys.modules[name] = None\n"
              f"import importlib\nfor m in {modules!r}: importlib.import_module(m)\n"
              "print('ok')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"

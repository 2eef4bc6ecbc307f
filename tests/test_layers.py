"""One direction of dependency: no module imports from a layer above its own (the README's Layout table).

Lowest first. A module may import any lower layer; within a layer only the pairs in SAME_LAYER. Imports are
read from the source (relative and absolute `bumplab.` ones, inside functions too), not executed.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOT_THE_EXTENSION = {"tests", "tools", "locks", "docs", "farm", "dist", "out"}

LAYERS = (
    ("errors", "manifest", "choices", "progress", "atomic", "interrupts"),  # plain Python, nothing of BumpLab
    ("bake",),  # numpy and OpenImageIO, never bpy
    ("compat",),  # every difference between Blender versions
    ("blender",),  # Blender data <-> arrays
    ("shading",),  # node trees
    ("setup",),  # the technique service
    ("planning", "comparison", "scenes"),  # use the service; never each other
    ("props", "properties", "preferences"),  # option declarations, scene settings, preferences
    ("operators", "panels", "commands", "benchmarks", "cli", "cli_command", "__init__"),  # callers
)
SAME_LAYER = {("properties", "props"), ("preferences", "props"), ("commands", "cli"), ("cli_command", "cli"),
              ("cli", "__init__")}
PANELS_MAY_IMPORT = {"choices"}  # panels only draw
RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}


def _unit(parts):
    """The layer unit a module path (parts below the root) belongs to: its folder, or a root module's name."""
    if not parts:
        return "__init__"
    name = parts[0][:-3] if parts[0].endswith(".py") else parts[0]
    return name if name in RANK else "__init__"


def imported_units(relative_path, source):
    """The units a module at `relative_path` (below the root) imports, from its source."""
    package = list(relative_path.parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(source)):
        targets = []
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[:len(package) - node.level + 1]
            if node.module:
                targets.append(base + node.module.split("."))
            else:
                targets += [base + [alias.name] for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "bumplab":
            targets.append(node.module.split(".")[1:] or [alias.name for alias in node.names][:1])
        elif isinstance(node, ast.Import):
            targets += [alias.name.split(".")[1:] for alias in node.names if alias.name.split(".")[0] == "bumplab"]
        found.update(_unit(target) for target in targets)
    return found


def violations(relative_path, source):
    """'a -> b' for every import of `source` that goes up, sideways without leave, or out of a panel's reach."""
    me = _unit(relative_path.parts)
    bad = []
    for other in sorted(imported_units(relative_path, source) - {me}):
        allowed = RANK[other] < RANK[me] or (me, other) in SAME_LAYER
        if me == "panels" and other not in PANELS_MAY_IMPORT:
            allowed = False
        if not allowed:
            bad.append(f"{relative_path}: {me} -> {other}")
    return bad


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        relative = path.relative_to(ROOT)
        if relative.parts[0] in NOT_THE_EXTENSION or relative.parts[0].startswith("."):
            continue
        yield relative, path.read_text()


def test_every_unit_of_the_extension_has_a_layer():
    units = {_unit(relative.parts) for relative, _ in _modules()}
    named = {relative.parts[0].removesuffix(".py") for relative, _ in _modules()}
    assert named - set(RANK) == set() and units <= set(RANK)


def test_no_module_imports_from_a_layer_above_its_own():
    found = [v for relative, source in _modules() for v in violations(relative, source)]
    assert found == []


def test_the_check_sees_an_upward_import():
    assert violations(Path("blender/mesh.py"), "from ..setup import techniques\n") == \
        ["blender/mesh.py: blender -> setup"]
    assert violations(Path("planning/measure.py"), "def f():\n    from ..comparison.runner import compare\n") == \
        ["planning/measure.py: planning -> comparison"]
    assert violations(Path("commands/plan.py"), "from bumplab.operators.plan_effects import summary\n") == \
        ["commands/plan.py: commands -> operators"]
    assert violations(Path("bake/normals.py"), "from .. import compat\n") == ["bake/normals.py: bake -> compat"]
    assert violations(Path("panels/sidebar.py"), "from ..setup import techniques\n") == \
        ["panels/sidebar.py: panels -> setup"]
    assert violations(Path("setup/techniques.py"), "from ..blender.mesh import resolve_uv_map\n") == []

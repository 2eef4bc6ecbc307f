"""`bumplab bench TARGET`: benchmarks that measure ratios side by side in one process."""

import importlib

TARGETS = {
    "tangents": "BumpLab tangents versus Blender's calc_tangents, ~10k to ~8M corners, first call and warm; "
                "--fuzz N: random meshes against calc_tangents",
    "bake": "accuracy and time of every height-to-normal filter on analytic height fields",
    "batch": "a batch of 50 height maps at 1024², serial against --jobs 2, first run and re-run",
    "tangent_bases": "a MikkTSpace normal map decoded with Lengyel and render-triangle tangents; their times",
    "pom": "steps steep parallax, POM and relief need at 80-89 degrees: numpy reference and Cycles renders",
    "deformation": "an object-space against a tangent-space normal map on a bent cylinder, in degrees",
    "shadows": "POM's self-shadow with 4-32 steps against true displacement's shadows (IoU), and its time",
    "bump": "Blinn's 1978 bump (numpy) against Cycles' Bump node on planes and a sphere, and its time",
}


def add_arguments(parser):
    targets = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name, help_text in TARGETS.items():
        sub = targets.add_parser(name, help=help_text, description=help_text)
        module = importlib.import_module(f"..benchmarks.{name}", __package__)
        module.add_arguments(sub)
        sub.set_defaults(bench_run=module.run)


def run(args) -> int:
    return args.bench_run(args)

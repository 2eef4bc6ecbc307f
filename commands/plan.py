"""`bumplab plan SCENE.blend`: the cheapest technique per object under a pixel budget, from geometry and cameras
alone; `--apply` sets them up (only what changed) and saves the file.

Exit status (`commands.arguments`): 0; 1 when the file does not open, cannot be planned or (with --apply)
cannot be saved, which is checked before anything is planned; 2 for a bad argument (a budget outside 0.01 to
1000 px, a file that does not exist).
"""

import json
import sys

from .arguments import BAD_ARGUMENT, fail


def add_arguments(parser):
    parser.add_argument("file", metavar="SCENE.blend", help="the .blend file to plan")
    parser.add_argument("--budget-px", type=float, default=0.5, metavar="PX",
                        help="largest error allowed, in pixels of parallax shift or silhouette (0.01 to 1000; "
                             "default 0.5)")
    parser.add_argument("--apply", action="store_true", help="set the chosen techniques up and save the file")
    parser.add_argument("--json", action="store_true", help="print the plan as JSON (one line) on stdout")


def run(args) -> int:
    from ..blender.stdout import to_stderr as stdout_to_stderr
    from .blend_file import open_argument

    with stdout_to_stderr():  # stdout is for the plan (--json)
        import bpy

    from ..cli import extension_registered
    from ..bake.options import OptionError
    from ..props import check

    try:
        check("plan_budget", args.budget_px, "--budget-px")
    except OptionError as error:
        return fail("plan", str(error), BAD_ARGUMENT)
    with extension_registered():
        path, status = open_argument("plan", args.file, saving=args.apply)
        if status is not None:
            return status
        return _plan(args, path, bpy.context.scene)


def _plan(args, path, scene) -> int:
    from ..errors import BumpLabError
    from ..planning.apply import apply_plan
    from ..planning.results import params_text, store_plan, summary
    from ..planning.scene import frames, plan_scene, planned_objects
    from ..progress import TerminalProgress
    from ..props import check
    from .blend_file import save_blend

    try:
        check("height_scale", scene.bumplab.height_scale, "the scene's height scale")
        progress = TerminalProgress(len(frames(scene, planned_objects(scene))), quiet=args.json)
        entries = plan_scene(scene, args.budget_px, progress)
        counts = apply_plan(scene, entries) if args.apply else None
    except BumpLabError as error:
        return fail("plan", f"{path}: {error}")
    store_plan(scene.bumplab, entries)
    if counts is not None:
        for warning in counts["warnings"]:
            print(f"bumplab plan: warning: {warning}", file=sys.stderr)
        try:
            save_blend(path)
        except BumpLabError as error:
            return fail("plan", str(error))
    if args.json:
        print(json.dumps(entries if counts is None else {"plan": entries, "applied": counts}))
    else:
        for entry in entries:
            print(f"{entry['object']}: {entry['technique']} {params_text(entry['params'])}".rstrip()
                  + f" ({entry['predicted_error_px']:.2f} px) - {entry['reason']}")
        if not entries:
            print("no object with a BumpLab height material")
        if counts is not None:
            print(f"{summary(counts)}; saved {path}")
    return 0

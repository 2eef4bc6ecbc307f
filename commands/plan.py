"""`bumplab plan SCENE.blend`: the cheapest technique per object under a pixel budget, from geometry and cameras
alone; `--apply` sets them up (only what changed) and saves the file."""

import json
import sys


def add_arguments(parser):
    parser.add_argument("file", metavar="SCENE.blend", help="the .blend file to plan")
    parser.add_argument("--budget-px", type=float, default=0.5, metavar="PX",
                        help="largest error allowed, in pixels of parallax shift or silhouette (default 0.5)")
    parser.add_argument("--apply", action="store_true", help="set the chosen techniques up and save the file")
    parser.add_argument("--json", action="store_true", help="print the plan as JSON (one line) on stdout")


def _error(message) -> int:
    print(f"bumplab plan: {message}", file=sys.stderr)
    return 1


def run(args) -> int:
    from ..blender.stdout import to_stderr as stdout_to_stderr
    from .blend_file import open_blend

    with stdout_to_stderr():  # stdout is for the plan (--json)
        import bpy

    from ..cli import extension_registered

    if not args.budget_px > 0:
        return _error(f"--budget-px must be positive, got {args.budget_px}")
    with extension_registered():
        path, error = open_blend(args.file)
        if error:
            return _error(error)
        return _plan(args, path, bpy.context.scene, stdout_to_stderr)


def _plan(args, path, scene, stdout_to_stderr) -> int:
    import bpy

    from ..errors import BumpLabError
    from ..planning.apply import apply_plan
    from ..planning.results import params_text, store_plan, summary
    from ..planning.scene import frames, plan_scene, planned_objects
    from ..progress import TerminalProgress

    try:
        progress = TerminalProgress(len(frames(scene, planned_objects(scene))), quiet=args.json)
        entries = plan_scene(scene, args.budget_px, progress)
        counts = apply_plan(scene, entries) if args.apply else None
    except BumpLabError as error:
        return _error(f"{path}: {error}")
    store_plan(scene.bumplab, entries)
    if counts is not None:
        for warning in counts["warnings"]:
            print(f"bumplab plan: warning: {warning}", file=sys.stderr)
        with stdout_to_stderr():  # Blender reports the save on stdout
            bpy.ops.wm.save_mainfile()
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

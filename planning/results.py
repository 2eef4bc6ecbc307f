"""A plan as people read it: parameters in a few characters, what applying it did in one line, and the entries
stored in `scene.bumplab.plan` for the Plan panel. Shared by `bumplab.plan_effects` and `bumplab plan`."""


def params_text(params):
    """POM steps or a subdivision level in a few characters, for the panel and the terminal."""
    if "steps" in params:
        return f"{params['steps']} steps + {params.get('refine', 0)}"
    if "subdivision" in params:
        return f"level {params['subdivision']}"
    return ""


def store_plan(settings, entries):
    """The plan's entries into `settings.plan` (scene.bumplab), replacing the previous plan."""
    settings.plan.clear()
    for entry in entries:
        item = settings.plan.add()
        item.object_name = entry["object"]
        item.technique = entry["technique"]
        item.params = params_text(entry["params"])
        item.reason = entry["reason"]
        item.predicted_px = entry["predicted_error_px"]


def summary(counts):
    """What `planning.apply.apply_plan` did, in one line."""
    return (f"{counts['set_up']} set up, {counts['cleared']} cleared, {counts['unchanged']} unchanged; "
            f"{counts['bakes']} bake(s), tangents for {counts['tangents']} mesh(es)")

"""Which objects a button acts on: one rule for every BumpLab operator that works on meshes."""


def target_meshes(context):
    """The selected mesh objects, the active one first; with none selected, the active object if it is a mesh.
    Each object once."""
    view_layer = getattr(context, "view_layer", None)
    active = view_layer.objects.active if view_layer is not None else getattr(context, "active_object", None)
    selected = [obj for obj in (getattr(context, "selected_objects", None) or ()) if obj.type == 'MESH']
    if not selected:
        return [active] if active is not None and active.type == 'MESH' else []
    if active in selected:
        selected.remove(active)
        selected.insert(0, active)
    return selected

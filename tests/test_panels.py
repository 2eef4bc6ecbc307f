"""Panels cannot draw headless, so each `draw` runs against a recording stand-in for UILayout that
checks every property it shows exists and every operator it offers is registered."""

import pytest


class RecordingLayout:
    """Stands in for bpy.types.UILayout: sub-layouts share one record of what was drawn."""

    def __init__(self, bpy, record=None):
        self._bpy = bpy
        self.record = record if record is not None else {"props": [], "operators": [], "errors": [], "labels": []}
        self.enabled = True
        self.active = True
        self.use_property_split = False
        self.use_property_decorate = False
        self.alignment = 'EXPAND'
        self.scale_x = self.scale_y = 1.0

    def _child(self, *args, **kwargs):
        return RecordingLayout(self._bpy, self.record)

    row = column = box = split = column_flow = grid_flow = _child

    def _check_property(self, data, path):
        if data is None:
            self.record["errors"].append(f"property {path!r} drawn on None")
        elif path not in data.bl_rna.properties:
            self.record["errors"].append(f"{data.bl_rna.identifier} has no property {path!r}")
        else:
            self.record["props"].append(f"{data.bl_rna.identifier}.{path}")

    def prop(self, data, path, **kwargs):
        self._check_property(data, path)

    def prop_search(self, data, path, search_data, search_path, **kwargs):
        self._check_property(data, path)
        self._check_property(search_data, search_path)

    def template_ID(self, data, path, new="", open="", **kwargs):
        self._check_property(data, path)
        for idname in filter(None, (new, open)):
            self._check_operator(idname)

    def _check_operator(self, idname):
        module, name = idname.split(".", 1)
        try:
            rna = getattr(getattr(self._bpy.ops, module), name).get_rna_type()
        except (AttributeError, KeyError):
            self.record["errors"].append(f"operator {idname} is not registered")
            return None
        self.record["operators"].append(idname)
        return rna

    def operator(self, idname, **kwargs):
        rna = self._check_operator(idname)
        return OperatorProperties(rna, self.record)

    def label(self, text="", **kwargs):
        self.record["labels"].append(text)

    def separator(self, **kwargs):
        pass


class OperatorProperties:
    """What `layout.operator()` returns: only the operator's own properties may be set on it."""

    def __init__(self, rna, record):
        object.__setattr__(self, "_rna", rna)
        object.__setattr__(self, "_record", record)

    def __setattr__(self, name, value):
        if self._rna is not None and name not in self._rna.properties:
            self._record["errors"].append(f"{self._rna.identifier} has no property {name!r}")


class Context:
    def __init__(self, bpy, space_tree_type=None):
        self.scene = bpy.context.scene
        self.active_object = bpy.context.view_layer.objects.active
        self.object = self.active_object
        self.preferences = bpy.context.preferences
        self.space_data = type("Space", (), {"tree_type": space_tree_type})()


def _panels():
    from bumplab.panels import classes
    return classes


@pytest.fixture(params=["empty scene", "active mesh"])
def context(addon, request):
    bpy = addon
    if request.param == "active mesh":
        mesh = bpy.data.meshes.new("Panel Mesh")
        mesh.uv_layers.new(name="UVMap")
        obj = bpy.data.objects.new("Panel Mesh", mesh)
        bpy.context.scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
    return bpy


@pytest.mark.parametrize("panel_name", [cls.__name__ for cls in _panels()])
def test_panel_draws_only_real_properties_and_registered_operators(context, panel_name):
    bpy = context
    panel_class = getattr(bpy.types, panel_name)
    ctx = Context(bpy, space_tree_type='ShaderNodeTree')
    if hasattr(panel_class, "poll"):
        assert panel_class.poll(ctx)
    layout = RecordingLayout(bpy)
    _draw_with(panel_class, layout, ctx)
    assert layout.record["errors"] == []
    assert layout.record["props"] or layout.record["operators"], "the panel drew nothing"


def _draw_with(panel_class, layout, ctx):
    # A registered Panel's `layout` is read-only, so draw through a plain stand-in self.
    stand_in = type("PanelSelf", (), {"layout": layout})()
    panel_class.draw(stand_in, ctx)


def test_shader_editor_panels_hide_outside_shader_trees(addon):
    bpy = addon
    for cls in _panels():
        if cls.bl_space_type == 'NODE_EDITOR':
            assert not cls.poll(Context(bpy, space_tree_type='GeometryNodeTree'))


def test_the_recording_layout_catches_a_wrong_property_and_operator(addon):
    bpy = addon
    layout = RecordingLayout(bpy)
    layout.prop(bpy.context.scene.bumplab, "no_such_setting")
    layout.operator("bumplab.no_such_operator")
    assert len(layout.record["errors"]) == 2


def test_panels_sit_in_the_bumplab_tab_of_both_editors():
    spaces = {(cls.bl_space_type, cls.bl_category) for cls in _panels()}
    assert spaces == {('VIEW_3D', "BumpLab"), ('NODE_EDITOR', "BumpLab")}


def test_one_table_describes_the_techniques_and_says_which_is_cheapest(addon):
    """Regression: the Technique enum called Bump the cheapest, the sidebar the normal map."""
    bpy = addon
    from bumplab.choices import TECHNIQUES

    cheapest = [key for key, _label, description, cost in TECHNIQUES if "cheapest" in (description + cost).lower()]
    assert cheapest == ['NORMAL']
    from bumplab.properties import BumpLabSettings

    enum = BumpLabSettings.bl_rna.properties["technique"].enum_items
    for key, label, description, cost in TECHNIQUES:
        assert (enum[key].name, enum[key].description) == (label, description)
        bpy.context.scene.bumplab.technique = key
        layout = RecordingLayout(bpy)
        _draw_with(bpy.types.BUMPLAB_PT_view3d_technique, layout, Context(bpy))
        assert cost in layout.record["labels"]

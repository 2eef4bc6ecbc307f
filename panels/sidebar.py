"""BumpLab's sidebar panels, in the 3D View and in the Shader Editor (tab "BumpLab").

Each panel's drawing is written once as a mixin and shown in both editors; panels only draw.
"""

import textwrap

import bpy

from ..choices import TECHNIQUE_COSTS, TECHNIQUE_OPTIONS


class _SidebarPanel:
    bl_region_type = 'UI'
    bl_category = "BumpLab"


class _InShaderEditor:
    @classmethod
    def poll(cls, context):
        return getattr(context.space_data, "tree_type", None) == 'ShaderNodeTree'


class _HeightPanel(_SidebarPanel):
    bl_label = "BumpLab"

    def draw(self, context):
        settings = context.scene.bumplab
        col = self.layout.column()
        col.template_ID(settings, "height_image", open="image.open")
        col.prop(settings, "height_scale")
        obj = context.active_object
        if obj is not None and obj.type == 'MESH':
            col.prop_search(settings, "uv_map", obj.data, "uv_layers")
        else:
            col.prop(settings, "uv_map")
        col = self.layout.column(align=True)
        col.operator("bumplab.compute_tangents", icon='ORIENTATION_NORMAL')
        col.operator("bumplab.build_demo_scene", icon='SCENE_DATA')


class _BakePanel(_SidebarPanel):
    bl_label = "Normal Map Bake"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        settings = context.scene.bumplab
        col = self.layout.column()
        col.prop(settings, "backend")
        col.prop(settings, "filter")
        col.prop(settings, "convention")
        col.prop(settings, "depth")
        col.prop(settings, "wrap")
        col.prop(settings, "output_dir")
        self.layout.operator("bumplab.bake_normal_map", icon='IMAGE_DATA')
        box = self.layout.box()
        box.label(text="Tangent <-> Object Space", icon='ORIENTATION_LOCAL')
        col = box.column()
        col.template_ID(settings, "normal_map_image", open="image.open")
        col.prop(settings, "convert_to")
        col.prop(settings, "padding")
        col.operator("bumplab.convert_normal_map", icon='FILE_REFRESH')


class _ComparePanel(_SidebarPanel):
    bl_label = "Compare"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        col = self.layout.column()
        col.label(text="Every technique against true displacement", icon='INFO')
        col.operator("bumplab.compare", icon='GRAPH')


class _PlanPanel(_SidebarPanel):
    bl_label = "Plan"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        settings = context.scene.bumplab
        col = self.layout.column()
        col.prop(settings, "plan_budget")
        row = col.row(align=True)
        row.operator("bumplab.plan_effects", icon='VIEWZOOM', text="Plan").apply = False
        row.operator("bumplab.plan_effects", icon='CHECKMARK', text="Plan and Set Up").apply = True
        for entry in settings.plan:
            box = self.layout.box()
            box.label(text=f"{entry.object_name}: {entry.technique} {entry.params}".rstrip(), icon='OBJECT_DATA')
            col = box.column(align=True)
            for line in textwrap.wrap(entry.reason, 44):
                col.label(text=line)


class _TechniquePanel(_SidebarPanel):
    bl_label = "Technique"

    def draw(self, context):
        settings = context.scene.bumplab
        col = self.layout.column()
        col.prop(settings, "technique")
        col.label(text=TECHNIQUE_COSTS[settings.technique], icon='INFO')
        for name in TECHNIQUE_OPTIONS.get(settings.technique, ()):
            if name in ("shadow_steps", "shadow_softness") and settings.shadow_light is None:
                continue
            col.prop(settings, name)
        row = self.layout.row(align=True)
        row.operator("bumplab.setup_material", icon='MATERIAL')
        row.operator("bumplab.clear_material", icon='X', text="")


def _panel(name, mixin, space, parent=None, extra=()):
    attributes = {"bl_space_type": space, "bl_idname": name}
    if parent is not None:
        attributes["bl_parent_id"] = parent
    return type(name, (*extra, mixin, bpy.types.Panel), attributes)


BUMPLAB_PT_view3d = _panel("BUMPLAB_PT_view3d", _HeightPanel, 'VIEW_3D')
BUMPLAB_PT_view3d_technique = _panel("BUMPLAB_PT_view3d_technique", _TechniquePanel, 'VIEW_3D', "BUMPLAB_PT_view3d")
BUMPLAB_PT_view3d_bake = _panel("BUMPLAB_PT_view3d_bake", _BakePanel, 'VIEW_3D', "BUMPLAB_PT_view3d")
BUMPLAB_PT_view3d_compare = _panel("BUMPLAB_PT_view3d_compare", _ComparePanel, 'VIEW_3D', "BUMPLAB_PT_view3d")
BUMPLAB_PT_view3d_plan = _panel("BUMPLAB_PT_view3d_plan", _PlanPanel, 'VIEW_3D', "BUMPLAB_PT_view3d")
BUMPLAB_PT_shader = _panel("BUMPLAB_PT_shader", _HeightPanel, 'NODE_EDITOR', extra=(_InShaderEditor,))
BUMPLAB_PT_shader_technique = _panel("BUMPLAB_PT_shader_technique", _TechniquePanel, 'NODE_EDITOR',
                                     "BUMPLAB_PT_shader", extra=(_InShaderEditor,))
BUMPLAB_PT_shader_bake = _panel("BUMPLAB_PT_shader_bake", _BakePanel, 'NODE_EDITOR', "BUMPLAB_PT_shader",
                                extra=(_InShaderEditor,))
BUMPLAB_PT_shader_compare = _panel("BUMPLAB_PT_shader_compare", _ComparePanel, 'NODE_EDITOR', "BUMPLAB_PT_shader",
                                   extra=(_InShaderEditor,))
BUMPLAB_PT_shader_plan = _panel("BUMPLAB_PT_shader_plan", _PlanPanel, 'NODE_EDITOR', "BUMPLAB_PT_shader",
                                extra=(_InShaderEditor,))

# Parents before their children.
classes = (BUMPLAB_PT_view3d, BUMPLAB_PT_view3d_technique, BUMPLAB_PT_view3d_bake, BUMPLAB_PT_view3d_compare,
           BUMPLAB_PT_view3d_plan, BUMPLAB_PT_shader, BUMPLAB_PT_shader_technique, BUMPLAB_PT_shader_bake,
           BUMPLAB_PT_shader_compare, BUMPLAB_PT_shader_plan)

"""Planning: the cheapest technique per object that keeps the predicted error under a pixel budget.

`frustum` and `model` are numpy only (no bpy): clipping against a camera's view volume and the error model.
`scene` reads cameras, frames and meshes from Blender; `apply` sets the chosen techniques up through
`setup.techniques`; `results` is the plan in words for the panel and the terminal; `measure` renders the
probes (`blender.render`) the model is calibrated and checked on.
"""

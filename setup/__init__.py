"""The technique service: what the operators, the planner, the comparison and the command line share.

`techniques` validates a setup for every object before anything changes (`validate` returns a `SetupPlan`) and
builds it (`apply` returns what it did: objects, bakes, tangent computations, warnings); `modifiers` is its
object side (Subdivision, Displace, adaptive subdivision); `normal_maps` bakes the normal maps a setup reads
and the *Bake Normal Map* file; `tangents` computes and stores tangents for several meshes at once;
`height_sources` reads setups back out of a blend file. Imports `shading/`, `blender/`, `bake/`, `compat`,
`choices` and `errors`; errors are `errors.BumpLabError` subclasses.
"""

"""Enum items and the technique descriptions, shared by the option declarations, the sidebar and the setups
(no bpy needed)."""

FILTER_ITEMS = (
    ('CENTRAL', "Central", "2-tap central difference: sharpest, most sensitive to noise"),
    ('SOBEL', "Sobel", "3x3 Sobel: smooths across the derivative"),
    ('SCHARR', "Scharr", "3x3 Scharr: best rotational symmetry of the 3x3 filters"),
    ('PREWITT', "Prewitt", "3x3 Prewitt: box smoothing across the derivative"),
    ('SOBEL5', "Sobel 5x5", "5x5 Sobel: smoothest, for noisy height maps"),
    ('SPECTRAL', "Spectral", "FFT derivative: exact for band-limited tiling maps (wrap only)"),
)

CONVENTION_ITEMS = (
    ('OPENGL', "OpenGL (Y+)", "Green points up the texture: Blender, Substance, Unity"),
    ('DIRECTX', "DirectX (Y-)", "Green points down the texture: Unreal, 3ds Max"),
)

DEPTH_ITEMS = (
    ('8', "8-bit", "8-bit integer PNG/TIFF"),
    ('16', "16-bit", "16-bit integer PNG/TIFF"),
    ('HALF', "Half", "16-bit float EXR"),
    ('FLOAT', "Float", "32-bit float EXR"),
)

BACKEND_ITEMS = (
    ('NUMPY', "BumpLab", "BumpLab's own filters: fast, no render engine needed"),
    ('CYCLES', "Cycles Bake", "Cycles tangent-space normal bake of a Bump node on the active object"),
)

# Every technique once: (id, label, what it does and cannot do, what it costs). The enum's tooltip, the
# sidebar's cost line, the setup's frame label and the operator's report all read this table. Per shading
# sample the normal map is the cheapest (one read of a baked map); the Bump node reads the height three times
# (it differentiates by sampling beside the point) but needs no bake.
TECHNIQUES = (
    ('BUMP', "Bump", "Bump node on the height: nothing to bake; no occlusion, no silhouette",
     "3 height reads, nothing baked; no occlusion, no silhouette"),
    ('NORMAL', "Normal Map", "Normal map baked from the height: the cheapest to shade; no occlusion, no silhouette",
     "Cheapest: 1 read of a baked map; no occlusion, no silhouette"),
    ('PARALLAX', "Parallax", "Parallax offset mapping with offset limiting: shifts every texture; no occlusion",
     "3 reads and a bake, shifts all textures; no occlusion, no silhouette"),
    ('POM', "Parallax Occlusion", "Ray march through the height: occlusion; no silhouette, cost grows with steps",
     "2 + steps + refinements reads and a bake; occludes, no silhouette"),
    ('DISPLACEMENT', "Displacement", "Real geometry: silhouettes and occlusion; costs memory and time",
     "Real geometry: silhouettes; costs memory and time"),
)
TECHNIQUE_ITEMS = tuple((key, label, description) for key, label, description, _cost in TECHNIQUES)
TECHNIQUE_LABELS = {key: label for key, label, _description, _cost in TECHNIQUES}
TECHNIQUE_COSTS = {key: cost for key, _label, _description, cost in TECHNIQUES}
# The options of its own a technique reads besides the height image and scale (the sidebar draws them, the
# setup checks their ranges); the others are ignored by it.
TECHNIQUE_OPTIONS = {
    'NORMAL': ("space",),
    'POM': ("steps", "refine", "shadow_light", "shadow_steps", "shadow_softness"),
    'DISPLACEMENT': ("displacement_mode", "subdivision", "midlevel"),
}

DISPLACEMENT_MODE_ITEMS = (
    ('MODIFIER', "Modifier", "Simple Subdivision plus a Displace modifier: real geometry in every engine"),
    ('MATERIAL', "Material", "Material displacement with Cycles adaptive subdivision: render time only"),
)

POM_VARIANT_ITEMS = (  # the identifiers of bake.parallax.VARIANTS
    ('STEEP', "Steep Parallax", "Linear march only: the first sample under the surface"),
    ('POM', "Parallax Occlusion", "Linear march, then interpolation between the last two samples (Tatarchuk)"),
    ('RELIEF', "Relief", "Linear march, then bisection of the last interval (Policarpo): most accurate per read"),
)

POM_NORMAL_ITEMS = (  # the identifiers of bake.parallax.NORMAL_SOURCES
    ('HEIGHT', "Height", "Shading normal from the height at the hit: 4 reads, no bake, the more accurate"),
    ('MAP', "Normal Map", "Shading normal from the baked normal map at the hit: 1 read and a bake"),
)

NORMAL_SPACE_ITEMS = (  # the identifiers of setup.normal_spaces.SPACES
    ('TANGENT', "Tangent Space", "Relative to the surface's tangent frame: follows deformation"),
    ('OBJECT', "Object Space", "Relative to the object's axes: what many bakers and sculpting tools write; "
                               "wrong where the mesh deforms"),
)

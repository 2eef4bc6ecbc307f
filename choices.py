"""Enum items shared by the scene settings, the preferences and the operators (no bpy needed)."""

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

TECHNIQUE_ITEMS = (
    ('BUMP', "Bump", "Bump node on the height: cheapest; no occlusion, no silhouette"),
    ('NORMAL', "Normal Map", "Normal map baked from the height: one texture read; no occlusion, no silhouette"),
    ('PARALLAX', "Parallax", "Parallax offset mapping with offset limiting: shifts every texture; no occlusion"),
    ('POM', "Parallax Occlusion", "Ray march through the height: occlusion; no silhouette, cost grows with steps"),
    ('DISPLACEMENT', "Displacement", "Real geometry: silhouettes and occlusion; costs memory and time"),
)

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

"""Side-by-side comparison of the techniques against a true-displacement reference (Blender side)."""

"""Shader node trees BumpLab builds: material setups, parallax groups, the tangent-frame decode."""

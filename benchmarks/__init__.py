"""Benchmarks behind `bumplab bench`: ratios measured side by side in one process."""

"""Benchmarks behind `bumplab bench`: ratios measured side by side in one process."""

import argparse


def at_least(minimum):
    """An argparse type for a count: an integer of at least `minimum`; anything else is a usage error (exit
    status 2, the option named), not a traceback from an empty median or a zero-sized map."""
    def count(text):
        value = int(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    return count

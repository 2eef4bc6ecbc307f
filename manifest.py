"""The extension's own manifest, read at run time for its id and version."""

import tomllib
from pathlib import Path

MANIFEST_PATH = Path(__file__).with_name("blender_manifest.toml")


def read_manifest() -> dict:
    with open(MANIFEST_PATH, "rb") as handle:
        return tomllib.load(handle)

"""Subcommands of the `bumplab` command line; see `cli.py`."""

"""Subcommands of the ``onwing`` command line, one module each (see executive.cli)."""

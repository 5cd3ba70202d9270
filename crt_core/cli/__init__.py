"""The ``crt`` command: argument parsing and dispatch to the library (nothing else lives here).

- :mod:`.commands`: the parser, the subcommands that need no run grid, error classification and ``main``
- :mod:`.runs`: ``crt train``, ``evaluate`` and ``grid``
- :mod:`.human`: ``crt human mos``, ``errors`` and ``import``
"""
from crt_core.cli.commands import build_parser, main

__all__ = ["build_parser", "main"]

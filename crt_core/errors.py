"""Failures of the environment rather than of the user's input: the CLI exits 3 for them (2 is bad input).

- :class:`EnvironmentFailure`: the base (a ``RuntimeError``, so callers that degrade gracefully, such as SPICE's
  "n/a with the reason", still catch it).
- :class:`JavaError`: Java is missing, fails to start, or a Java process (PTB tokenizer, METEOR, SPICE) hung
  past :func:`java_timeout`.

Disk full (``OSError`` with ``ENOSPC``/``EDQUOT``) is classified in :func:`crt_core.cli.commands.main` directly.
"""
from __future__ import annotations


class EnvironmentFailure(RuntimeError):
    """Something the machine lacks or did wrong (not the user's input)."""


class JavaError(EnvironmentFailure):
    """Java missing, failing or hung."""



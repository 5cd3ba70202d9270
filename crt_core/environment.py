"""Failures of the environment rather than of the user's input: the CLI exits 3 for them (2 is bad input).

- :class:`EnvironmentFailure`: the base (a ``RuntimeError``, so callers that degrade gracefully, such as SPICE's
  "n/a with the reason", still catch it).
- :class:`JavaError`: Java is missing, fails to start, or a Java process (PTB tokenizer, METEOR, SPICE) hung
  past :func:`java_timeout`.

Disk full (``OSError`` with ``ENOSPC``/``EDQUOT``) is classified in :func:`crt_core.cli.main` directly.
"""
from __future__ import annotations

import os

JAVA_TIMEOUT_ENV = "CRT_JAVA_TIMEOUT"
DEFAULT_JAVA_TIMEOUT_S = 600.0


class EnvironmentFailure(RuntimeError):
    """Something the machine lacks or did wrong (not the user's input)."""


class JavaError(EnvironmentFailure):
    """Java missing, failing or hung."""


def java_timeout() -> float:
    """Seconds one Java call may take: ``$CRT_JAVA_TIMEOUT`` (default 600; a METEOR call covers one whole
    scoring request, a PTB call one tokenisation of all sentences)."""
    raw = os.environ.get(JAVA_TIMEOUT_ENV)
    if raw is None or raw.strip() == "":
        return DEFAULT_JAVA_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"${JAVA_TIMEOUT_ENV}={raw!r}: must be a number of seconds") from None
    if not value > 0:
        raise ValueError(f"${JAVA_TIMEOUT_ENV}={raw!r}: must be > 0")
    return value

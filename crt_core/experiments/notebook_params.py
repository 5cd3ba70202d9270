"""The parameters every notebook takes (papermill's ``parameters`` cell), turned into one profile.

Every notebook under ``notebooks/`` starts with the same four parameters::

    profile = "smoke"    # smoke | default | paper
    data_root = None     # None = the profile's folder
    seeds = None         # None = the profile's seeds, e.g. [0, 1]
    device = None        # None = the profile's (train.device, "auto"); "cpu", "cuda", ...

:func:`notebook_profile` applies them to the named profile through the same ``section.key=value`` overrides as
``crt ... --set`` (so a bad value is the same clear error), and returns the overrides too, for the functions
that take a profile name plus overrides (:func:`crt_core.experiments.grid.ensure_runs`).
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from crt_core.config import Profile, apply_overrides, get_profile
from crt_core.training.distributed import resolve_device


def notebook_overrides(data_root: Any = None, seeds: Sequence[int] | None = None, device: str | None = None,
                       data_source: str | None = None) -> list[str]:
    """The ``--set`` overrides the notebook parameters stand for (empty when every parameter is None)."""
    out = []
    if data_root is not None:
        out.append(f"data.data_root={data_root}")
    if data_source is not None:
        out.append(f"data.source={data_source}")
    if seeds is not None:
        seeds = [seeds] if isinstance(seeds, int) else list(seeds)
        if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise ValueError(f"seeds={seeds!r}: must be a non-empty list of integers")
        out.append(f"seeds={json.dumps(seeds)}")
    if device is not None:
        out.append(f"train.device={device}")
    return out


def notebook_profile(profile: str, data_root: Any = None, seeds: Sequence[int] | None = None,
                     device: str | None = None, data_source: str | None = None) -> tuple[Profile, list[str]]:
    """The named profile with the notebook's parameters applied, and the overrides that did it."""
    overrides = notebook_overrides(data_root, seeds, device, data_source)
    return apply_overrides(get_profile(profile), overrides), overrides


def feature_device(profile: Profile) -> str:
    """The device the feature backbone runs on: the profile's ``train.device`` resolved ("auto" → cuda when
    available, else cpu)."""
    return str(resolve_device(profile.train.device))

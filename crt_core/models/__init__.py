"""The four methods behind one interface (``base.CaptionModel``), and the listener's network.

- :mod:`.base`: the model input (a batch of regions with roles, eq. 1) and the interface every method implements
- :mod:`.attention`: box multi-head attention, eqs. (3)-(9), and the decoder's multi-head attention
- :mod:`.crt`: CRT (and ORT, its context-only recipe with a shared region embedding), the paper's model in one pass
- :mod:`.crt_addons`: this repository's add-ons to CRT (:mod:`.crb_hook`, :mod:`.crb_position`, :mod:`.relations`,
  :mod:`.source_bin`, :mod:`.spatial_plan`), all off by default
- :mod:`.kv_cache`: preallocated keys and values for incremental decoding
- :mod:`.lstm_attention`, :mod:`.sat`, :mod:`.aben`: Show, Attend and Tell and ABEN
- :mod:`.listener`: the comprehension model that picks the target and the bin from a sentence and the scene
"""
from __future__ import annotations

import dataclasses

from crt_core.config import METHODS, ModelConfig
from crt_core.models.aben import ABEN
from crt_core.models.base import CaptionModel
from crt_core.models.crt import CRTModel
from crt_core.models.sat import SAT


def build_model(config: ModelConfig) -> CaptionModel:
    """A fresh model for ``config.method`` in {"crt", "ort", "sat", "aben"}.

    ORT is CRT's encoder-decoder over the context regions only with ORT's shared region embedding
    (``crt.SharedRegionEmbedding``); its streams are forced to ("context",) (on a copy of the config; the
    caller's config is not changed).
    """
    method = config.method
    if method == "crt":
        return CRTModel(config)
    if method == "ort":
        return CRTModel(dataclasses.replace(config, streams=("context",)))
    if method == "sat":
        return SAT(config)
    if method == "aben":
        return ABEN(config)
    raise ValueError(f"model.method: unknown method {method!r}; choose one of {METHODS}")


__all__ = ["CaptionModel", "build_model"]

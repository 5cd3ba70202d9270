"""The four methods behind one interface (``base.CaptionModel``)."""
from __future__ import annotations

import dataclasses

from crt_core.config import METHODS, ModelConfig
from crt_core.models import aben, sat
from crt_core.models.base import CaptionModel
from crt_core.models.crt import CRTModel


def build_model(config: ModelConfig) -> CaptionModel:
    """A fresh model for ``config.method`` in {"crt", "ort", "sat", "aben"}.

    ORT is CRT's encoder-decoder over the context regions only with ORT's shared region embedding
    (``crt.SharedRegionEmbedding``); its streams are forced to ("context",) (on a copy of the config; the
    caller's config is not changed). SAT and ABEN are imported lazily.
    """
    method = config.method
    if method == "crt":
        return CRTModel(config)
    if method == "ort":
        return CRTModel(dataclasses.replace(config, streams=("context",)))
    if method == "sat":
        return _model_class(sat, "SATModel", "SAT")(config)
    if method == "aben":
        return _model_class(aben, "ABENModel", "ABEN")(config)
    raise ValueError(f"model.method: unknown method {method!r}; choose one of {METHODS}")


def _model_class(module, *names: str) -> type[CaptionModel]:
    for name in names:
        cls = getattr(module, name, None)
        if cls is not None:
            return cls
    raise ImportError(f"{module.__name__} defines none of {names}")


__all__ = ["CaptionModel", "build_model"]

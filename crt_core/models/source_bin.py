"""The source bin (``model.crt.source_bin``, this repository's option, not the paper's): the bin holding the target
reaches the target slot through the destination's projection, so the decoder can name the source bin ("the red can
in the top left box") with what it learned naming destinations.

The target slot of h_V adds f_FC^dest(x_V^source) + tag (+ W_pos x_G^source with ``model.crt.position_in_crb``); the
learned tag, ``crb.source_tag`` (d,), tells it apart from the destination. The batch carries the bin's crop and
box (``FeatureBatch.source_bin_feat``/``source_bin_box``; the model says it reads them with
``CaptionModel.needs_source_bin``). A CRT option that needs the target and destination streams.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.models.base import ROLE_TARGET
from crt_core.models.crb_hook import CRBAddon, CRBInputs


class SourceBinInCRB(CRBAddon):
    """h_V + (f_FC^dest(x_V^source) + tag (+ W_pos x_G^source)) on the target slot."""

    name = "source_tag"

    @staticmethod
    def enabled(config: ModelConfig) -> bool:
        return bool(config.crt.source_bin)

    def weights(self, config: ModelConfig) -> nn.Parameter:
        return nn.Parameter(torch.zeros(config.d_model))

    def add(self, crb: nn.Module, h: Tensor, x: CRBInputs) -> Tensor:
        """h (B, R, d) → h + the source-bin term on the target slot (B, R, d)."""
        feat, box = x.source_bin
        if feat is None or box is None:
            raise ValueError("model.crt.source_bin needs the batch's source_bin_feat and source_bin_box (the bin "
                             "holding each target; FeatureStore.batch fills them)")
        term = crb.proj["destination"](feat) + crb.source_tag                      # (B, d)
        if crb.position is not None:
            term = term + crb.position(box.to(term.dtype))
        term = term[:, None, :] * (x.roles == ROLE_TARGET)[..., None].to(term.dtype)   # (B, R, d)
        return h + term.to(h.dtype)

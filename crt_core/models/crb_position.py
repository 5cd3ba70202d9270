"""Position in the CRB (``model.crt.position_in_crb``, this repository's option, not the paper's): each valid region
adds a linear projection of its own box x_G (eq. 2) to h_V, so the encoder knows where in the image a region is.

In the paper x_G feeds only the displacement Λ (unnumbered, Λ) that box attention weighs by, which is relative:
nothing else tells the encoder whether the target is in the left or the right half of the image. ORT's shared
region embedding has no position path, so this is a CRT option (:func:`crt_core.models.crt_addons.check_addons`).
"""
from __future__ import annotations

from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.models.crb_hook import CRBAddon, CRBInputs


class PositionInCRB(CRBAddon):
    """h_V + W_pos x_G on every valid slot; W_pos is ``crb.position``, an ``nn.Linear(4, d)``."""

    name = "position"

    @staticmethod
    def enabled(config: ModelConfig) -> bool:
        return bool(config.crt.position_in_crb)

    def weights(self, config: ModelConfig) -> nn.Module:
        return nn.Linear(4, config.d_model)

    def add(self, crb: nn.Module, h: Tensor, x: CRBInputs) -> Tensor:
        """h (B, R, d) → h + W_pos x_G · valid (B, R, d)."""
        if x.boxes is None:
            raise ValueError("model.crt.position_in_crb needs the region boxes")
        return h + crb.position(x.boxes.to(h.dtype)) * x.valid[..., None].to(h.dtype)   # (B, R, d)

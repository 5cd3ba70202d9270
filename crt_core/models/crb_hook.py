"""The one hook of the Case Relation Block for this repository's add-ons to h_V (none of them is the paper's).

The paper's CRB (:class:`crt_core.models.crt.CaseRelationBlock`) computes h_V = f_FC^role(x_V) + e_role. An add-on
(:class:`CRBAddon`) then adds a term of its own to h_V, in one loop at the end of the CRB's ``forward``:

- :class:`crt_core.models.crb_position.PositionInCRB` (``model.crt.position_in_crb``): W_pos x_G on every valid slot;
- :class:`crt_core.models.relations.RelationsInCRB` (``model.crt.relations``): the look-alike relation terms;
- :class:`crt_core.models.source_bin.SourceBinInCRB` (``model.crt.source_bin``): the bin holding the target, on the
  target slot.

:func:`crt_core.models.crt_addons.attach_crb_addons` chooses them from the config. An add-on keeps no weights of its
own: they are registered on the CRB under the attribute the add-on names (``crb.position``, ``crb.relation``,
``crb.source_tag``), which are the state_dict names every checkpoint holds, and None when the add-on is off.
"""
from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from crt_core.config import ModelConfig


@dataclass(frozen=True)
class CRBInputs:
    """What the CRB was given, and which slots it found valid."""

    feats: Tensor                                   # (B, R, D)  x_V in the CRB order [targ, dest, cont...]
    roles: Tensor                                   # (B, R)     long, ROLE_*; a stream not seen: ROLE_PAD
    boxes: Tensor | None                            # (B, R, 4)  x_G normalised xyxy
    valid: Tensor                                   # (B, R)     bool, slots of an active, non-padding role
    source_bin: tuple[Tensor | None, Tensor | None]   # (B, D), (B, 4): the bin holding the target, or None


class CRBAddon:
    """An addition to h_V: ``weights(config)`` creates its parameters once (registered on the CRB as
    ``crb.<name>``), ``add(crb, h, x)`` returns h (B, R, d) plus its term."""

    name: str = ""        # the CRB attribute that holds its weights (a state_dict prefix: keep it)

    @staticmethod
    def enabled(config: ModelConfig) -> bool:
        raise NotImplementedError

    def weights(self, config: ModelConfig) -> nn.Module | nn.Parameter:
        raise NotImplementedError

    def add(self, crb: nn.Module, h: Tensor, x: CRBInputs) -> Tensor:
        raise NotImplementedError

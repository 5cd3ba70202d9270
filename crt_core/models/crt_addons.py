"""This repository's add-ons to the paper's CRT (none is the paper's; every one is off in the default config), in one
place: which are on for a config, the checks of their fields, and what they add after the encoder.

=============== ============================= ============================================ ===========================
add-on          ModelConfig field             where it acts                                module
=============== ============================= ============================================ ===========================
signed geometry ``displacement_variant``      Λ of box attention keeps the offsets' sign   :mod:`crt_core.geometry`
position        ``crt.position_in_crb``       h_V + W_pos x_G (the CRB hook)                :mod:`.crb_position`
relations       ``crt.relations``             h_V + look-alike terms (the CRB hook); the   :mod:`.relations`
                                              same-kind loss after the encoder
source bin      ``crt.source_bin``            the target slot of h_V (the CRB hook)        :mod:`.source_bin`
spatial plan    ``crt.spatial_plan``,         a head on the encoder's target slot; its     :mod:`.spatial_plan`
                ``crt.plan_inputs``           decision on BOS
=============== ============================= ============================================ ===========================

Every field but the shared ``displacement_variant`` is in the config's group ``ModelConfig.crt``
(:class:`crt_core.model_config.CRTAddOns`), whose defaults are the paper's CRT.

:mod:`crt_core.models.crt` reaches them only through this module: :func:`check_addons` and
:func:`attach_crb_addons` (the CRB's one hook, :class:`~crt_core.models.crb_hook.CRBAddon`) when it is built,
:func:`spatial_plan_for` for its plan head, :func:`encoded_state` after the encoder, and the plan embedding on BOS
(:func:`~crt_core.models.spatial_plan.with_plan`). The signed geometry is a variant of Λ itself, chosen by name in
:func:`crt_core.geometry.displacement`.
"""
from __future__ import annotations

from typing import Any

from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.errors import UserError
from crt_core.models.base import ROLE_PAD, FeatureBatch
from crt_core.models.crb_hook import CRBAddon
from crt_core.models.crb_position import PositionInCRB
from crt_core.models.relations import RELATION_KINDS, UNLABELLED, RelationsInCRB, same_kind_loss
from crt_core.models.source_bin import SourceBinInCRB
from crt_core.models.spatial_plan import PLAN_INPUTS, SpatialPlan, plan_loss

# The CRB add-ons in the order they create their weights (the generator's draws at init) and add to h_V.
CRB_ADDONS: tuple[type[CRBAddon], ...] = (PositionInCRB, RelationsInCRB, SourceBinInCRB)
ADDON_LOSSES = ("same_kind_loss", "plan_loss")      # the state's weighted auxiliary losses, when present


def check_addons(config: ModelConfig) -> None:
    """The add-on fields that do not go together with each other or with the method (UserError naming the field)."""
    crt, ort = config.crt, config.method == "ort"
    if crt.position_in_crb and ort:
        raise UserError("model.crt.position_in_crb: ORT's shared region embedding has no position path; it is a "
                        "CRT option")
    if crt.relations not in RELATION_KINDS:
        raise UserError(f"model.crt.relations must be one of {RELATION_KINDS}, got {crt.relations!r}")
    if crt.relations != "none" and (ort or "target" not in config.streams):
        raise UserError("model.crt.relations compares the context with the target slot: a CRT option that needs "
                        "the target stream")
    if crt.source_bin and (ort or not {"target", "destination"} <= set(config.streams)):
        raise UserError("model.crt.source_bin adds the target's bin through the destination's projection: a CRT "
                        "option that needs the target and destination streams")
    if crt.spatial_plan and (ort or "target" not in config.streams):
        raise UserError("model.crt.spatial_plan reads the encoder's target slot: a CRT option that needs the "
                        "target stream")
    if crt.plan_inputs not in PLAN_INPUTS:
        raise UserError(f"model.crt.plan_inputs must be one of {PLAN_INPUTS}, got {crt.plan_inputs!r}")
    if crt.spatial_plan and crt.plan_inputs == "score" and crt.relations == "none":
        raise UserError("model.crt.plan_inputs='score' reads the look-alike score of model.crt.relations; set "
                        "model.crt.relations to 'cosine' or 'learned'")
    if crt.relations == "learned" and not crt.same_kind_weight > 0:
        raise UserError(f"model.crt.relations='learned' trains its embedding by the pairwise objective alone: "
                        f"model.crt.same_kind_weight must be > 0, got {crt.same_kind_weight}")


def attach_crb_addons(crb: nn.Module, config: ModelConfig) -> tuple[CRBAddon, ...]:
    """Register every CRB add-on's weights on ``crb`` under its name (None when it is off) → the add-ons that are
    on, in :data:`CRB_ADDONS` order (the paper's CRT: none)."""
    on = []
    for kind in CRB_ADDONS:
        addon = kind()
        enabled = addon.enabled(config)
        setattr(crb, addon.name, addon.weights(config) if enabled else None)
        if enabled:
            on.append(addon)
    return tuple(on)


def spatial_plan_for(config: ModelConfig) -> SpatialPlan | None:
    """The plan head of ``model.crt.spatial_plan`` (None without it): on the target slot, the look-alike score
    beside it with ``model.crt.relations``, or the score alone with ``model.crt.plan_inputs='score'``."""
    crt = config.crt
    if not crt.spatial_plan:
        return None
    return SpatialPlan(config.d_model, crt.plan_threshold, extra=int(crt.relations != "none"),
                       reads_slot=crt.plan_inputs == "slot")


def encoded_state(config: ModelConfig, crb: nn.Module, plan: SpatialPlan | None, batch: FeatureBatch,
                  memory: Tensor) -> dict[str, Any]:
    """What the add-ons put in the encoder's state (nothing for the paper's CRT), memory (B, R', d), from the
    regions of the streams the model sees (``crb.seen_roles``: under an ablation without the context stream the
    context regions count for nothing here either):

    - ``same_kind_loss``: model.crt.same_kind_weight × the pairwise same-kind objective over the batch's labelled
      regions, when the model learns its relations and the batch carries ``region_kinds`` (training batches);
    - ``plan`` (B,) long, the decoder's plan (the batch's labels, else the head's decision), ``plan_logit`` (B,),
      and ``plan_loss`` (model.crt.plan_weight × the head's BCE) when the batch has ``plan_labels``.
    """
    state: dict[str, Any] = {}
    relation = getattr(crb, "relation", None)
    roles = crb.seen_roles(batch.region_roles)          # (B, R): a stream the model does not see is padding
    if relation is not None and relation.embedding is not None and batch.region_kinds is not None:
        kinds = batch.region_kinds.masked_fill(roles == ROLE_PAD, UNLABELLED)     # (B, R): seen regions only
        loss, _ = same_kind_loss(relation.embedding, batch.region_feats, kinds)
        state["same_kind_loss"] = config.crt.same_kind_weight * loss
    if plan is not None:      # the target is slot 0 of the CRB order, kept by drop_empty_slots
        extra = None if relation is None else relation.similarities(
            batch.region_feats, batch.region_boxes, roles)[2]                   # (B, 1) look-alike score
        logit = plan.logit(memory[:, 0], extra)                                  # (B,)
        state["plan"] = plan.choose(logit, batch.plan_labels)                     # (B,) long
        state["plan_logit"] = logit
        if batch.plan_labels is not None:
            state["plan_loss"] = config.crt.plan_weight * plan_loss(logit, batch.plan_labels)
    return state

"""Worked examples for teaching: the paper's equations computed term by term in plain Python, beside the
vectorised library function that the model uses, so a reader can check one against the other; and the model
whose geometric weights notebook 02 draws (:func:`geometry_model`)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pandas as pd
import torch

from crt_core.config import Profile
from crt_core.geometry import RATIO_EPS, displacement
from crt_core.models import build_model
from crt_core.models.base import CaptionModel
from crt_core.paths import display_path
from crt_core.training import load_run_model


def displacement_worked_example(box_m: tuple[float, float, float, float],
                                box_n: tuple[float, float, float, float]) -> pd.DataFrame:
    """The unnumbered Λ for one pair of normalised xyxy boxes, term by term (the paper's text: δw = |xmin_m − xmin_n|,
    δh = |ymin_m − ymin_n|), next to :func:`crt_core.geometry.displacement` on the same pair."""
    (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = box_m, box_n
    w_m, h_m, w_n, h_n = ax1 - ax0, ay1 - ay0, bx1 - bx0, by1 - by0
    dw, dh = abs(ax0 - bx0), abs(ay0 - by0)
    by_hand = [math.log(max(dw / w_m, RATIO_EPS)), math.log(max(dh / h_m, RATIO_EPS)),
               math.log(w_n / w_m), math.log(h_n / h_m)]
    lam = displacement(torch.tensor([box_m, box_n], dtype=torch.float64))[0, 1].tolist()
    return pd.DataFrame({
        "term": ["log(δw / w_m)", "log(δh / h_m)", "log(w_n / w_m)", "log(h_n / h_m)"],
        "inputs": [f"δw={dw:.4f}, w_m={w_m:.4f}", f"δh={dh:.4f}, h_m={h_m:.4f}",
                   f"w_n={w_n:.4f}, w_m={w_m:.4f}", f"h_n={h_n:.4f}, h_m={h_m:.4f}"],
        "by hand": by_hand,
        "geometry.displacement": lam,
    })


def geometry_model(cfg: Profile, vocab_size: int, feat_dim: int, checkpoint: str | Path | None,
                   seed: int = 0) -> tuple[CaptionModel, str, bool]:
    """The model whose ω_G (eq. 3) notebook 02 draws → (model in eval mode, a sentence saying which it is,
    trained?). The trained run's ``checkpoint`` (e.g. the grid's CRT (g) run of the profile) when it exists and
    fits this data (its vocabulary size and feature width); else (or with ``checkpoint`` None) an untrained CRT
    of ``cfg`` initialised as training initialises it, ``torch.manual_seed(seed)`` then ``build_model``, with the
    reason."""
    reason = "no trained checkpoint was asked for"
    if checkpoint is not None:
        checkpoint = Path(checkpoint)
        reason = f"there is no trained checkpoint at {display_path(checkpoint)} yet (notebook 03 trains it)"
        if checkpoint.is_file():
            model, run_profile, ckpt = load_run_model(checkpoint)
            if (run_profile.model.vocab_size, run_profile.model.feat_dim) == (vocab_size, feat_dim):
                return model, (f"ω_G is the trained CRT's: run {checkpoint.parent.name}, its best checkpoint "
                               f"(step {ckpt.get('step')})."), True
            reason = (f"the trained checkpoint {display_path(checkpoint)} has vocabulary "
                      f"{run_profile.model.vocab_size} and features {run_profile.model.feat_dim}, this data "
                      f"{vocab_size} and {feat_dim}")
    model_cfg = dataclasses.replace(cfg.model, vocab_size=vocab_size, feat_dim=feat_dim)
    torch.manual_seed(seed)
    return build_model(model_cfg).eval(), (f"ω_G is an UNTRAINED model's (seed {seed}), because {reason}: its "
                                           f"pattern shows the mechanism, not what training learns."), False

"""Worked examples for teaching: the paper's equations computed term by term in plain Python, beside the
vectorised library function that the model uses, so a reader can check one against the other; the model
whose geometric weights notebook 02 draws (:func:`geometry_model`); and what the context regions are, said from
the configuration the runs read (:func:`context_description`, :func:`target_copy_sentence`,
:func:`crops_as_read`), so the notebooks' words cannot disagree with the model's input."""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import pandas as pd
import torch

from crt_core.config import DataConfig, FeatureConfig, Profile
from crt_core.data.records import BBox, Scene
from crt_core.features.detector import NEAREST_RULE, ORDER_RULE, box_iou, check_context_config, simulate_detections
from crt_core.geometry import RATIO_EPS, displacement
from crt_core.models import build_model
from crt_core.models.base import ROLE_PAD, CaptionModel
from crt_core.paths import display_path
from crt_core.report.figures.viz import sample_crops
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


# ---- the context regions, as the runs read them ------------------------------------------------------------
def context_description(data_cfg: DataConfig) -> str:
    """One sentence saying what the context regions X_cont are under ``data_cfg.context`` (the mode the feature
    store and so every run reads, :mod:`crt_core.features.detector`), with its cap N and order."""
    check_context_config(data_cfg)
    if data_cfg.context == "annotated_nearest":
        return (f"The context regions (data.context = \"annotated_nearest\") are {NEAREST_RULE}, at most "
                f"N = {data_cfg.max_context}; the target is not among them.")
    return (f"The context regions (data.context = \"detector\") are what a simulated object detector finds in the "
            f"whole image: every object, the target included, with jittered boxes (mean IoU "
            f"{data_cfg.detector_iou:g} with the true box) and a share of {data_cfg.detector_miss_rate:g} missed, "
            f"in reading order ({ORDER_RULE}), at most N = {data_cfg.max_context}; the same regions for every "
            f"target of an image.")


def target_copy(scene: Scene, target: int, data_cfg: DataConfig, width: float, height: float
                ) -> tuple[int, BBox] | None:
    """(index among the context regions, box) of the target's own detection, the copy of the target a detector
    puts among the context; None in ``"annotated_nearest"`` mode, when the detector missed the target, or when
    it falls beyond the first ``max_context`` in reading order."""
    check_context_config(data_cfg)
    if data_cfg.context == "annotated_nearest":
        return None
    found = simulate_detections(scene.image_file, [o.bbox for o in scene.objects], width, height, data_cfg)
    k = next((k for k, source in enumerate(found.source) if source == target), None)
    return None if k is None or k >= data_cfg.max_context else (k, found.boxes[k])


def target_copy_sentence(scene: Scene, target: int, data_cfg: DataConfig, width: float, height: float) -> str:
    """Whether the target appears twice in this sample's regions (its own row and, in ``"detector"`` mode, its
    detection among the context), and what tells the two apart."""
    if data_cfg.context == "annotated_nearest":
        check_context_config(data_cfg)
        return ("The context holds only the other annotated objects, so the target appears once, in its own row; "
                "the role embedding marks that row as the target.")
    copy = target_copy(scene, target, data_cfg, width, height)
    if copy is None:
        return ("In this sample the detector's output holds no copy of the target (missed, or beyond the first "
                f"N = {data_cfg.max_context} in reading order), so the target appears once, in its own row.")
    k, box = copy
    return (f"In this sample the target's own detection is context region {k + 1} (IoU "
            f"{box_iou(box, scene.objects[target].bbox):.2f} with the annotated box): the target appears twice, once "
            f"in its own row with the target role and once among the context with the context role. The role "
            f"embedding marks which row is the target, but nothing marks context region {k + 1} as its copy: the "
            f"model can only learn it from their near-identical features and boxes (Λ's offset terms far below 0, "
            f"its size terms near 0).")


def crops_as_read(image: torch.Tensor, scene: Scene, target: int, bins: dict[str, BBox], features: FeatureConfig,
                  data_cfg: DataConfig) -> list[tuple[str, "object"]]:
    """:func:`crt_core.report.figures.viz.sample_crops` in the run's own context mode and cap (the crops the model reads:
    target, destination, then up to N context regions), the target's own detection labelled as such.
    ``image`` (3, H, W) in [0, 1]."""
    crops = sample_crops(image, scene, target, bins, features.crop_margin, features.crop_size,
                         data_cfg.max_context, data_cfg=data_cfg)
    copy = target_copy(scene, target, data_cfg, image.shape[2], image.shape[1])
    if copy is not None:
        label, crop = crops[2 + copy[0]]
        crops[2 + copy[0]] = (f"{label} (target's copy)", crop)
    return crops


# ---- ORT's Λ, for notebook 02's exercise -------------------------------------------------------------------
def largest_size_term(boxes: torch.Tensor, variant: str = "paper") -> float:
    """The largest |size term| |log(w_n / w_m)|, |log(h_n / h_m)| of Λ over every pair of ``boxes`` (R, 4)."""
    return float(displacement(boxes, variant)[..., 2:].abs().max())


def size_term_direction(boxes: torch.Tensor) -> str:
    """"smaller", "larger" or "the same": the largest |size term| of ORT's Λ against the paper's, over ``boxes``."""
    ort, paper = largest_size_term(boxes, "ort"), largest_size_term(boxes, "paper")
    return "smaller" if ort < paper else ("larger" if ort > paper else "the same")


def omega_g_under(model: CaptionModel, batch, variant: str) -> torch.Tensor:
    """Encoder layer 1's ω_G (H, n, n) over the n real regions of a one-sample ``batch``, as ``model`` computes it
    with the displacement ``variant`` ("paper", "ort", "signed") and its own W_G: a copy of the model whose
    encoder reads that Λ."""
    other = copy.deepcopy(model).eval()
    other.encoder.config = dataclasses.replace(other.encoder.config, displacement_variant=variant)
    with torch.no_grad():
        geo = other.encode(batch, capture_attention=True)["encoder_attention"][0]["geo"][0]   # (H, R', R')
    valid = batch.region_roles[0] != ROLE_PAD                                                 # (R,)
    if geo.shape[-1] != valid.shape[0]:
        valid = valid[batch.region_roles.ne(ROLE_PAD).any(dim=0)]                         # empty slots dropped
    return geo[:, valid][:, :, valid]

"""Readable figures for the notebooks (issue 12, item 9): encoder attention tied to the scene, and ablation
curves that can be told apart.

- :func:`attention_on_scene_figure`: for one encoder layer, ω_G (eq. 3) and ω (eq. 6) as heatmaps whose axes are
  labelled "query region" / "key region" with role names (target, destination, context k), colour bars with
  their units, and beside them the image with the target, the destination and the ``k`` regions the target's
  query attends to most, drawn and ranked.
- :func:`ablation_curves_figure`: validation curves of the ablation conditions (a)-(g), one panel per stream
  group (one stream, two streams), the full model (g) repeated in every panel as the reference, each line
  labelled at its end.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from crt_core.config import ABLATIONS
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET
from crt_core.report.viz import CONTEXT_COLOUR, DESTINATION_COLOUR, TARGET_COLOUR, _read_jsonl

ROLE_NAMES = {ROLE_TARGET: "target", ROLE_DESTINATION: "destination"}
ROLE_COLOURS = {ROLE_TARGET: TARGET_COLOUR, ROLE_DESTINATION: DESTINATION_COLOUR, ROLE_CONTEXT: CONTEXT_COLOUR}


def role_names(roles: Sequence[int]) -> list[str]:
    """Readable names of the non-padding regions in CRB order: target, destination, context 1, context 2, ..."""
    out, k = [], 0
    for r in (int(x) for x in roles):
        if r == ROLE_PAD:
            continue
        if r == ROLE_CONTEXT:
            k += 1
            out.append(f"context {k}")
        elif r in ROLE_NAMES:
            out.append(ROLE_NAMES[r])
        else:
            raise ValueError(f"unknown region role {r}")
    return out


def top_keys(weights: np.ndarray, query: int, k: int) -> list[int]:
    """The ``k`` key indices the ``query`` row of ``weights`` (R, R) attends to most, heaviest first."""
    row = np.asarray(weights, dtype=float)[query]
    return [int(i) for i in np.argsort(-row, kind="stable")[:k]]


def _labelled_heatmap(ax, matrix: np.ndarray, labels: Sequence[str], title: str, unit: str) -> None:
    im = ax.imshow(matrix, cmap="viridis", aspect="equal")
    step = max(1, len(labels) // 16)                 # at most ~16 tick labels, always target and destination
    ticks = sorted(set(range(0, len(labels), step)) | {i for i, n in enumerate(labels) if not n.startswith("c")})
    ax.set_xticks(ticks, [labels[i] for i in ticks], rotation=60, ha="right", fontsize=7)
    ax.set_yticks(ticks, [labels[i] for i in ticks], fontsize=7)
    ax.set_xlabel("key region (attended to)", fontsize=8)
    ax.set_ylabel("query region (attending)", fontsize=8)
    ax.set_title(title, fontsize=9)
    bar = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    bar.set_label(unit, fontsize=7)
    bar.ax.tick_params(labelsize=7)


def attention_on_scene_figure(layer: Mapping[str, Any], image: np.ndarray, boxes: np.ndarray, roles: np.ndarray,
                              k: int = 3, head: int | None = None, layer_name: str = "last layer"):
    """ω_G and ω of one encoder layer (``layer`` as :func:`attention_viz.encoder_attention` returns it; heads
    averaged, or head ``head``) and the scene: ``boxes`` (R, 4) normalised xyxy and ``roles`` (R,) of the
    non-padding regions in CRB order. The image shows the target (its role colour, thick), the destination bin
    and the ``k`` keys the target's query weights most in ω, numbered by rank with their weight."""
    geo, w = (np.asarray(layer[n], dtype=float) for n in ("geo", "weights"))
    geo, w = (m.mean(axis=0) if head is None else m[head] for m in (geo, w))
    roles = np.asarray(roles)
    labels = role_names(roles)
    if len(labels) != w.shape[0] or len(boxes) != w.shape[0]:
        raise ValueError(f"attention_on_scene_figure: {w.shape[0]} regions in ω, {len(labels)} roles, "
                         f"{len(boxes)} boxes")
    which = "mean over heads" if head is None else f"head {head}"
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), gridspec_kw={"width_ratios": [1, 1, 1.15]})
    _labelled_heatmap(axes[0], geo, labels, f"ω_G, eq. (3): what the geometry allows ({layer_name}, {which})",
                      "ω_G = ReLU(f_em(Λ) W_G), unnormalised, ≥ 0")
    _labelled_heatmap(axes[1], w, labels, f"ω, eq. (6): where each query looks ({layer_name}, {which})",
                      "ω, attention weight (each row sums to 1)")
    ax = axes[2]
    h, wd = image.shape[:2]
    ax.imshow(np.clip(image, 0, 1) * 0.6)
    target = int(np.flatnonzero(roles == ROLE_TARGET)[0]) if (roles == ROLE_TARGET).any() else 0
    ranked = top_keys(w, target, k)
    for i, box in enumerate(boxes):
        role = int(roles[i])
        if role == ROLE_CONTEXT and i not in ranked:
            continue
        x0, y0, x1, y1 = (np.asarray(box) * np.array([wd, h, wd, h])).tolist()
        colour = ROLE_COLOURS.get(role, CONTEXT_COLOUR)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=colour,
                               linewidth=2.4 if role != ROLE_CONTEXT else 1.6,
                               linestyle="-" if role != ROLE_DESTINATION else "--"))
        tag = labels[i]
        if i in ranked:
            tag = f"#{ranked.index(i) + 1} {tag} ω={w[target, i]:.2f}"
        ax.text(x0, max(y0 - 4, 8), tag, color="white", fontsize=7, va="bottom",
                bbox={"facecolor": colour, "alpha": 0.8, "pad": 1, "edgecolor": "none"})
    ax.set_title(f"the target's query: its top {k} keys in ω (target solid, destination dashed)", fontsize=9)
    ax.set_axis_off()
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- ablation curves
STREAM_GROUPS = {"one stream": ("a", "b", "c"), "two streams": ("d", "e", "f")}


def _condition_label(condition: str) -> str:
    short = {"context": "cont", "destination": "dest", "target": "targ"}
    return f"({condition}) " + "+".join(short[s] for s in ABLATIONS[condition])


def ablation_curves_figure(run_dirs: Mapping[str, str | Path], reference: str = "g"):
    """Validation selection metric against training samples, one panel per stream group of ``STREAM_GROUPS``;
    ``run_dirs`` maps a condition letter to its run folder (``curves/valid.jsonl``). The ``reference`` condition
    (the full model) is drawn in every panel in black, dashed; each line carries its label at its last point."""
    fig, axes = plt.subplots(1, len(STREAM_GROUPS), figsize=(11, 3.6), sharey=True, squeeze=False)
    metric = None
    for ax, (group, conditions) in zip(axes[0], STREAM_GROUPS.items()):
        for cond in (*conditions, reference):
            valid = _read_jsonl(Path(run_dirs[cond]) / "curves" / "valid.jsonl") if cond in run_dirs else []
            if not valid:
                continue
            metric = valid[0]["selection_metric"]
            x, y = [r["samples"] for r in valid], [r["value"] for r in valid]
            style = {"color": "black", "linestyle": "--"} if cond == reference else {}
            line, = ax.plot(x, y, marker="o", markersize=3, linewidth=1.4, **style)
            ax.annotate(_condition_label(cond), (x[-1], y[-1]), xytext=(4, 0), textcoords="offset points",
                        fontsize=7, color=line.get_color(), va="center")
        ax.set_title(f"{group} vs all (g)", fontsize=9)
        ax.set_xlabel("training samples")
        ax.margins(x=0.25)
    axes[0, 0].set_ylabel(f"valid {metric or 'selection metric'}")
    fig.tight_layout()
    return fig

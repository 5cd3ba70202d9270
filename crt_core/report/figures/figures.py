"""Readable figures for the notebooks: encoder attention tied to the scene,
ablation curves that can be told apart, and the augmentation study's accuracies with their intervals.

- :func:`attention_on_scene_figure`: for one encoder layer, the target's query: on the image, every region's box
  in the colour of the weight ω (eq. 6) the target puts on it, the heaviest keys ranked; beside it, those keys'
  ω against ω_G (eq. 3) normalised over the keys, the share the geometry alone would give.
- :func:`ablation_curves_figure`: validation curves of the ablation conditions (a)-(g), one panel per stream
  group (one stream, two streams), the full model (g) repeated in every panel as the reference, x from 0.
- :func:`augmentation_figure`: the listener's test accuracies per training set, seeds as dots and the mean
  with its t-interval, on axes that show differences of a few points.

What each figure shows in numbers is said under it by :mod:`.figure_captions`, generated from the same data.
"""
from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.patches import Rectangle
from scipy import stats

from crt_core.config import ABLATIONS
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET
from crt_core.report.figures.viz import (CONTEXT_COLOUR, DESTINATION_COLOUR, SAMPLES_FORMAT, TARGET_COLOUR, mark_stop,
                                         read_jsonl, stop_legend_handles)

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


def target_query_row(layer: Mapping[str, Any], roles: np.ndarray, head: int | None = None) -> dict[str, Any]:
    """The target's query row of one encoder layer (``layer`` as :func:`.encoder_viz.encoder_attention`
    returns it): ``weights`` ω (R,) over the keys (sums to 1), ``geometry`` ω_G normalised over the keys (R,),
    i.e. what ω would be if every visual logit ω_A were equal (eq. 6 with a constant ω_A), the target's index
    and the role names. Heads averaged, or head ``head``."""
    geo, w = (np.asarray(layer[n], dtype=float) for n in ("geo", "weights"))
    geo, w = (m.mean(axis=0) if head is None else m[head] for m in (geo, w))     # (R, R) each
    roles = np.asarray(roles)
    labels = role_names(roles)
    if len(labels) != w.shape[0]:
        raise ValueError(f"target_query_row: {w.shape[0]} regions in ω, {len(labels)} roles")
    if not (roles == ROLE_TARGET).any():
        raise ValueError("target_query_row: no target region among the roles")
    target = int(np.flatnonzero(roles == ROLE_TARGET)[0])
    g = geo[target]
    return {"target": target, "labels": labels, "roles": roles, "weights": w[target],
            "geometry": g / g.sum() if g.sum() > 0 else np.zeros_like(g)}


def attention_on_scene_figure(layer: Mapping[str, Any], image: np.ndarray, boxes: np.ndarray, roles: np.ndarray,
                              k: int = 8, head: int | None = None, layer_name: str = "last layer"):
    """Where the target's query looks in one encoder layer, on the scene and as numbers.

    Left: the image (dimmed) with every context region's box outlined in the colour of ω(target → region)
    (colour bar), the target light blue, the destination bin red and dashed, and the ``k`` heaviest keys
    numbered by rank.
    Right: those ``k`` keys as bars, ω (what the layer applies) beside ω_G normalised over the keys (what the
    geometry alone would give), plus one bar for all the other keys together, so every bar chart sums to 1.
    ``boxes`` (R, 4) normalised xyxy and ``roles`` (R,) are the non-padding regions in CRB order; ``layer`` as
    :func:`.encoder_viz.encoder_attention` returns it (heads averaged, or head ``head``)."""
    row = target_query_row(layer, roles, head)
    w, g, labels = row["weights"], row["geometry"], row["labels"]
    roles = np.asarray(roles)
    if len(boxes) != len(w):
        raise ValueError(f"attention_on_scene_figure: {len(w)} regions in ω, {len(boxes)} boxes")
    k = min(k, len(w))
    ranked = top_keys(w[None], 0, k)
    which = "mean over heads" if head is None else f"head {head}"
    fig, (ax, bars) = plt.subplots(1, 2, figsize=(13, 4.9), gridspec_kw={"width_ratios": [1.35, 1]})

    h, wd = image.shape[:2]
    ax.imshow(np.clip(image, 0, 1) * 0.5)
    others = w[roles != ROLE_TARGET]                     # the target's own weight is its bar; scale the rest
    norm = Normalize(vmin=0.0, vmax=max(float(others.max()) if len(others) else 0.0, 1e-9))
    cmap = plt.get_cmap("plasma")
    for i in np.argsort(w, kind="stable"):                  # heaviest drawn last, on top
        x0, y0, x1, y1 = (np.asarray(boxes[i]) * np.array([wd, h, wd, h])).tolist()
        role = int(roles[i])
        edge = {ROLE_TARGET: TARGET_COLOUR, ROLE_DESTINATION: DESTINATION_COLOUR}.get(role, cmap(norm(w[i])))
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=edge,
                               linewidth=3.0 if role != ROLE_CONTEXT else 1.0 + 2.0 * norm(w[i]),
                               linestyle="--" if role == ROLE_DESTINATION else "-"))
        if i in ranked:
            ax.text(x0 + 2, y0 + 2, f"#{ranked.index(i) + 1}", color="black", fontsize=8, va="top", ha="left",
                    clip_on=True, bbox={"facecolor": "white", "alpha": 0.85, "pad": 1, "edgecolor": "none"})
    ax.set_xlim(0, wd)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    ax.set_title(f"the target's query ({layer_name}, {which}): a context box's colour is its ω\n"
                 f"target light blue, destination bin red dashed; #n: rank of the {k} heaviest keys", fontsize=9)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, fraction=0.035, pad=0.02)
    bar.set_label("ω(target → context region), eq. (6)", fontsize=9)
    bar.ax.tick_params(labelsize=8)

    rest = [i for i in range(len(w)) if i not in ranked]
    names = [f"#{r + 1} {labels[i]}" for r, i in enumerate(ranked)] + [f"all other {len(rest)} keys"]
    omega = [w[i] for i in ranked] + [float(w[rest].sum())]
    geometry = [g[i] for i in ranked] + [float(g[rest].sum())]
    y = np.arange(len(names))
    bars.barh(y - 0.2, omega, height=0.4, color="#5e35b1", label="ω (eq. 6): what the layer applies")
    bars.barh(y + 0.2, geometry, height=0.4, color="#b0bec5",
              label="ω_G normalised over keys: geometry alone")
    bars.set_yticks(y, names, fontsize=8)
    for tick, i in zip(bars.get_yticklabels(), [*ranked, None]):
        if i is not None and int(roles[i]) != ROLE_CONTEXT:
            tick.set_fontweight("bold")
    bars.invert_yaxis()
    bars.set_xlim(0, max(max(omega), max(geometry)) * 1.15 + 1e-9)
    bars.set_xlabel("share of the target query's attention (each colour sums to 1)", fontsize=9)
    bars.set_ylabel("key region, by ω rank", fontsize=9)
    bars.tick_params(axis="x", labelsize=8)
    bars.grid(axis="x", alpha=0.3)
    bars.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1, fontsize=8, frameon=False)
    bars.set_title("ω against what geometry alone would give", fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- ablation curves
STREAM_GROUPS = {"one stream": ("a", "b", "c"), "two streams": ("d", "e", "f")}


def _condition_label(condition: str) -> str:
    short = {"context": "cont", "destination": "dest", "target": "targ"}
    return f"({condition}) " + "+".join(short[s] for s in ABLATIONS[condition])


def ablation_curves_figure(run_dirs: Mapping[str, str | Path], reference: str = "g", seed: int | None = None):
    """Validation selection metric against training samples, one panel per stream group of ``STREAM_GROUPS``;
    ``run_dirs`` maps a condition letter to its run folder (``curves/valid.jsonl``). The ``reference`` condition
    (the full model) is drawn in every panel in black, dashed. Each curve marks its best point and its last one
    by why the run stopped (:func:`.viz.mark_stop`). The x axis runs from 0 to the longest run; the legend sits
    below each panel, off the data; ``seed`` names the one seed shown in the titles."""
    fig, axes = plt.subplots(1, len(STREAM_GROUPS), figsize=(12, 4.2), sharey=True, squeeze=False)
    metric, xmax = None, 0
    for ax, (group, conditions) in zip(axes[0], STREAM_GROUPS.items()):
        for cond in (*conditions, reference):
            valid = read_jsonl(Path(run_dirs[cond]) / "curves" / "valid.jsonl") if cond in run_dirs else []
            if not valid:
                continue
            metric = valid[0]["selection_metric"]
            x, y = [r["samples"] for r in valid], [r["value"] for r in valid]
            xmax = max(xmax, x[-1])
            style = {"color": "black", "linestyle": "--", "zorder": 3} if cond == reference else {}
            line, = ax.plot(x, y, marker="o", markersize=3, linewidth=1.4, label=_condition_label(cond), **style)
            mark_stop(ax, run_dirs[cond], valid, line.get_color())
        where = "" if seed is None else f", seed {seed}"
        ax.set_title(f"{group} against all three (g){where}", fontsize=10)
        ax.set_xlabel("training samples")
        ax.grid(alpha=0.3)
        ax.legend(handles=ax.get_legend_handles_labels()[0] + stop_legend_handles(), loc="upper center",
                  bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)
    for ax in axes[0]:
        ax.set_xlim(0, max(xmax, 1) * 1.02)
        ax.xaxis.set_major_formatter(SAMPLES_FORMAT)
    axes[0, 0].set_ylabel(f"valid {metric or 'selection metric'}")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------ augmentation (notebook 07)
def mean_t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``values`` and its two-sided Student-t interval at ``level`` over the
    n values (n − 1 degrees of freedom); low and high are NaN with fewer than 2 values."""
    x = np.asarray(values, dtype=float)
    if len(x) == 0 or not np.isfinite(x).all():
        raise ValueError(f"mean_t_interval: need finite values, got {x.tolist()}")
    mean = float(x.mean())
    if len(x) < 2:
        return mean, float("nan"), float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return mean, mean - half, mean + half


AUGMENTATION_COLUMNS = (("test target accuracy", "target"), ("test dest accuracy", "destination"))


def augmentation_intervals(df: Any, level: float = 0.95) -> list[dict[str, Any]]:
    """Per training set (in order of appearance) and accuracy of ``AUGMENTATION_COLUMNS``: the seeds, the
    per-seed values, and their mean with its t-interval (:func:`mean_t_interval`). ``df`` has one row per
    (training set, seed), as ``augmentation_study.augmentation_experiment`` returns it."""
    out = []
    for arm in dict.fromkeys(df["training set"]):
        rows = df[df["training set"] == arm].sort_values("seed")
        for col, name in AUGMENTATION_COLUMNS:
            mean, low, high = mean_t_interval(rows[col].to_numpy(float), level)
            out.append({"training set": arm, "accuracy": name, "seeds": rows["seed"].tolist(),
                        "values": rows[col].to_numpy(float).tolist(), "mean": mean, "low": low, "high": high})
    return out


def augmentation_figure(df: Any, level: float = 0.95, title: str = "listener trained with / without CRT "
                        "augmentation"):
    """The listener's test accuracies per training set, one panel per accuracy with its own y range (so a
    difference of a few points shows; never beyond 0-100, where a wide interval is cut): each seed a grey dot,
    the same seed joined across training sets (the comparison is paired by seed), and the mean with its
    ``level`` t-interval over seeds in black."""
    cells = augmentation_intervals(df, level)
    arms = list(dict.fromkeys(c["training set"] for c in cells))
    fig, axes = plt.subplots(1, len(AUGMENTATION_COLUMNS), figsize=(10, 3.9), squeeze=False)
    for ax, (_, name) in zip(axes[0], AUGMENTATION_COLUMNS):
        mine = [c for c in cells if c["accuracy"] == name]
        seeds = sorted({s for c in mine for s in c["seeds"]})
        for seed in seeds:
            pts = [(x, c["values"][c["seeds"].index(seed)]) for x, c in enumerate(mine) if seed in c["seeds"]]
            ax.plot(*zip(*pts), color="#9e9e9e", linewidth=0.8, marker="o", markersize=4, zorder=1)
        for x, c in enumerate(mine):
            err = None if not np.isfinite(c["low"]) else [[c["mean"] - c["low"]], [c["high"] - c["mean"]]]
            ax.errorbar([x + 0.12], [c["mean"]], yerr=err, fmt="D", color="black", markersize=5, capsize=4,
                        zorder=2)
        ax.set_xticks(range(len(arms)), [textwrap.fill(a, 18, break_on_hyphens=False, break_long_words=False) for a in arms], fontsize=8)
        ax.set_xlim(-0.4, len(arms) - 0.6)
        ax.margins(y=0.15)
        low, high = ax.get_ylim()                  # an accuracy stays in [0, 100]; a wider interval is cut there
        ax.set_ylim(max(low, 0.0), min(high, 100.0))
        ax.set_ylabel(f"listener test {name} accuracy (%)", fontsize=9)
        ax.set_title(f"{name} accuracy", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    n = len({s for c in cells for s in c["seeds"]})
    fig.suptitle(f"{title}: grey dots are the {n} seeds (joined per seed), black the mean with its "
                 f"{level:.0%} t-interval; each panel has its own y range", fontsize=9)
    fig.tight_layout()
    return fig

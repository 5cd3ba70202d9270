"""Attention and qualitative figures (notebook 05): the paper's Fig. 5 and per-token cross-attention (the
encoder's ω_G and ω are in :mod:`.encoder_viz`, the interactive explorer in :mod:`.explorer`).

Choices (documented here once, cited by the notebook):

- **Qualitative picks**: the rule is :mod:`crt_core.report.figures.pick_rule` (:func:`pick_examples`, re-exported here).
- **Per-token cross-attention** (:func:`token_attention`). Each generated token's cross-attention over the
  regions, from the **last decoder layer, averaged over its heads** (the last layer feeds the generator
  directly; single heads are noisier and specialise). :func:`token_attention_figure` shows it three ways, one
  row per token: the share on the target, the destination and all context regions together (a region's box
  area says nothing about its weight, and the context's mass is spread thinly over many boxes, so it is summed
  rather than painted); the weight of every region as a heatmap; and the scene with the regions named.
- **Qualitative titles** are the picks' labels (:mod:`crt_core.report.figures.pick_rule`): what the rule found, the
  bin the sentence names and the rank by per-sample CIDEr-D.
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Patch, Rectangle

from crt_core.data.bins import load_bin_layout
from crt_core.data.records import BBox, Scene
from crt_core.data.vocab import EOS_ID, PAD_ID, Vocabulary
from crt_core.decoding.search import greedy_decode
from crt_core.evaluation.predictions import PREDICTION_FIELDS, load_predictions as _load_predictions
from crt_core.features import image_path_of, load_image
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, CaptionModel, FeatureBatch
from crt_core.report.figures.pick_rule import (LOWEST, Pick, SampleVerdict,  # noqa: F401 (re-exported)
                                               per_sample_cider, pick_examples, verdicts)
from crt_core.report.figures.viz import CONTEXT_COLOUR, DESTINATION_COLOUR, TARGET_COLOUR, draw_scene

ROLE_COLOURS = {ROLE_TARGET: TARGET_COLOUR, ROLE_DESTINATION: DESTINATION_COLOUR, ROLE_CONTEXT: CONTEXT_COLOUR}


# ================================================================================================================
# predictions (the pick rule is crt_core.report.figures.pick_rule, re-exported here for the notebook's ``av.``)


def load_predictions(path: str | Path) -> dict[str, dict[str, Any]]:
    """A run's ``predictions.jsonl`` → {key: {"key", "dest_box", "prediction", "references"}}
    (:func:`crt_core.evaluation.predictions.load_predictions`, every field required)."""
    return _load_predictions(path, PREDICTION_FIELDS)


# ================================================================================================================
# the paper's Fig. 5


def scene_image(scene: Scene, data_dir: str | Path | None) -> np.ndarray:
    """The scene's image as an (H, W, 3) array in [0, 1]."""
    path = Path(scene.image_path) if scene.image_path else None
    if path is None or not path.is_file():
        if data_dir is None:
            where = f"{scene.source}: line {scene.line}: " if scene.source else ""
            raise FileNotFoundError(f"{where}field 'image_file': {scene.image_file!r} has no image_path; pass "
                                    f"data_dir")
        path = image_path_of(scene, data_dir)
    return load_image(path).permute(1, 2, 0).numpy()


def scene_bins(scene: Scene, data_dir: str | Path) -> dict[str, BBox]:
    """The dataset's bin boxes (``bins.json`` or the quadrants) at the size of ``scene``'s image."""
    image = scene_image(scene, data_dir)
    return load_bin_layout(data_dir, image.shape[1], image.shape[0])


def _scene_by_key(scenes: Sequence[Scene], key: str) -> tuple[Scene, int]:
    image_file, index = key.rsplit("#", 1)
    for s in scenes:
        if s.image_file == image_file:
            if not 0 <= int(index) < len(s.objects):
                raise IndexError(f"key {key!r}: object {index} out of range ({len(s.objects)} objects)")
            return s, int(index)
    raise KeyError(f"key {key!r}: image {image_file!r} is not among the scenes")


def _wrap(label: str, text: str, width: int) -> str:
    return textwrap.fill(f"{label}: {text}", width=width, subsequent_indent="    ")


def qualitative_figure(scenes: Sequence[Scene], picks: Sequence[Pick],
                       predictions_by_method: Mapping[str, Mapping[str, dict[str, Any] | str]],
                       bins: Mapping[str, BBox], data_dir: str | Path | None = None, wrap: int = 44):
    """The paper's Fig. 5: one panel per pick, the target box light blue and the destination bin red, and
    under it the first reference and each method's sentence (``predictions_by_method``: {"ABEN": {key: row or
    sentence}, "CRT": ...}); each title is the pick's label (its kind, the destination read from the CRT
    sentence and its rank by per-sample CIDEr-D), one legend above all panels. Returns the figure (one axes per
    pick)."""
    if not picks:
        raise ValueError("qualitative_figure: no picks")
    fig, axes = plt.subplots(1, len(picks), figsize=(4.6 * len(picks), 5.4), squeeze=False)
    for ax, pick in zip(axes[0], picks):
        scene, index = _scene_by_key(scenes, pick.key)
        draw_scene(scene, scene_image(scene, data_dir), target_index=index, bins=dict(bins), show_context=False,
                   ax=ax)
        if ax.get_legend() is not None:              # one legend for all panels, above them, off the images
            ax.get_legend().remove()
        ax.set_title(textwrap.fill(f"{pick.key} — {pick.label}", width=wrap + 12), fontsize=8)
        lines = [_wrap("Reference", scene.objects[index].instructions[0], wrap)]
        for method, preds in predictions_by_method.items():
            if pick.key not in preds:
                raise KeyError(f"qualitative_figure: method {method!r} has no prediction for {pick.key!r}")
            row = preds[pick.key]
            lines.append(_wrap(method, row["prediction"] if isinstance(row, dict) else str(row), wrap))
        ax.text(0.0, -0.03, "\n".join(lines), transform=ax.transAxes, va="top", ha="left", fontsize=8,
                family="monospace")
    fig.subplots_adjust(left=0.02, right=0.98, top=0.84, bottom=0.2, wspace=0.06)
    fig.legend(handles=[Patch(facecolor="none", edgecolor=TARGET_COLOUR, linewidth=2.5, label="target"),
                        Patch(facecolor="none", edgecolor=DESTINATION_COLOUR, linewidth=2.5,
                              label="destination bin asked for")],
               loc="upper center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize=9, frameon=False)
    return fig


# ================================================================================================================
# per-token cross-attention


@dataclass
class TokenAttention:
    """A greedy sentence and each step's cross-attention over the valid regions.

    ``weights`` (T, R_valid): decoder layer ``layer`` (1-based), mean over heads (``head`` None) or one head;
    ``tokens`` the T emitted tokens (EOS included when emitted); ``boxes`` (R_valid, 4) normalised xyxy;
    ``roles`` (R_valid,); ``labels`` targ, dest, c1...
    """

    tokens: list[str]
    weights: np.ndarray
    boxes: np.ndarray
    roles: np.ndarray
    labels: list[str]
    sentence: str
    layer: int = 1
    head: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def shares(self):
        """A DataFrame: per token, the attention mass on the target, the destination and all context."""
        cols = {"target": ROLE_TARGET, "destination": ROLE_DESTINATION, "context": ROLE_CONTEXT}
        data = {name: self.weights[:, self.roles == role].sum(axis=1) for name, role in cols.items()}
        return pd.DataFrame(data, index=pd.Index(self.tokens, name="token")).round(3)

    def most_attended(self, role: int = ROLE_TARGET) -> str:
        """The token whose attention puts the most weight on the regions of ``role`` (unrounded weights)."""
        mass = self.weights[:, self.roles == role].sum(axis=1)                 # (T,)
        if not len(mass):
            raise ValueError("most_attended: no tokens")
        return self.tokens[int(np.argmax(mass))]


def region_labels(roles: Sequence[int]) -> list[str]:
    """CRB-order labels of the non-padding regions: targ, dest, c1, c2, ..."""
    labels, k = [], 0
    for r in roles:
        r = int(r)
        if r == ROLE_TARGET:
            labels.append("targ")
        elif r == ROLE_DESTINATION:
            labels.append("dest")
        elif r == ROLE_CONTEXT:
            k += 1
            labels.append(f"c{k}")
        elif r != ROLE_PAD:
            raise ValueError(f"unknown region role {r}")
    return labels


def token_attention(model: CaptionModel, batch: FeatureBatch, vocab: Vocabulary, max_len: int,
                    layer: int = -1, head: int | None = None) -> TokenAttention:
    """Greedy-decode one sample with ``return_attention=True`` and keep, per emitted token, the decoder's
    cross-attention over the regions: layer ``layer`` (default the last), mean over heads or head ``head``."""
    if batch.batch_size != 1:
        raise ValueError(f"token_attention: expected a one-sample batch, got {batch.batch_size}")
    tokens, att = greedy_decode(model, batch, max_len=max_len, return_attention=True)  # (1, T), (1, T, L, H, R)
    if att.dim() != 5:
        raise ValueError(f"expected cross-attention (B, T, L, H, R), got shape {tuple(att.shape)}")
    ids = tokens[0].tolist()
    n = next((t + 1 for t, i in enumerate(ids) if i == EOS_ID), len(ids))         # keep EOS
    ids = ids[:n]
    if any(i == PAD_ID for i in ids):
        raise ValueError("token_attention: PAD inside the decoded sentence")
    n_layers = att.shape[2]
    if not -n_layers <= layer < n_layers:
        raise IndexError(f"layer {layer} out of range for {n_layers} decoder layers")
    layer = layer % n_layers + 1                                                 # 1-based, for the record
    per_layer = att[0, :n, layer - 1].float()                                    # (T, H, R)
    w = per_layer.mean(dim=1) if head is None else per_layer[:, head]            # (T, R)
    roles = batch.region_roles[0]
    valid = roles != ROLE_PAD
    if not bool(valid.any()):
        raise ValueError("token_attention: the sample has no regions")
    words = [vocab.itos[i] if 0 <= i < len(vocab) else "<unk>" for i in ids]
    return TokenAttention(tokens=words, weights=w[:, valid].cpu().numpy(),
                          boxes=batch.region_boxes[0][valid].cpu().numpy(),
                          roles=roles[valid].cpu().numpy(), labels=region_labels(roles[valid].tolist()),
                          sentence=vocab.decode(ids), layer=layer, head=head)


SHARE_COLOURS = {"target": TARGET_COLOUR, "destination": DESTINATION_COLOUR, "context": "#f9a825"}


def token_attention_figure(image: np.ndarray, att: TokenAttention, top_context: int = 3):
    """One generated sentence's cross-attention, in three linked panels (one row per token, top to bottom):

    - left, the token's attention split by role: target, destination and *all* context regions together (each
      bar sums to 1, so the context's share, spread thinly over many boxes, is as visible as the rest);
    - middle, the same weights per region (rows tokens, columns targ, dest, c1.. in the CRB order; colour bar);
    - right, the scene: the target (light blue), the destination bin (red, dashed) and the ``top_context``
      context regions with the most attention over the whole sentence, outlined and named as in the middle panel.

    Returns the figure (three panel axes, then the heatmap's colour bar)."""
    n = len(att.tokens)
    if n == 0:
        raise ValueError("token_attention_figure: no tokens")
    shares = att.shares()
    height = max(3.8, 0.3 * n + 1.9)
    fig, (ax_share, ax_heat, ax_scene) = plt.subplots(1, 3, figsize=(14, height),
                                                      gridspec_kw={"width_ratios": [0.9, 1.5, 1.25]})
    y = np.arange(n)
    rows = [f"{k + 1}. {t}" for k, t in enumerate(att.tokens)]
    left = np.zeros(n)
    for name, colour in SHARE_COLOURS.items():
        values = shares[name].to_numpy(float)
        ax_share.barh(y, values, left=left, color=colour, edgecolor="white", linewidth=0.5, label=name)
        for yi, (x0, v) in enumerate(zip(left, values)):
            if v >= 0.1:
                ax_share.text(x0 + v / 2, yi, f"{v:.0%}", ha="center", va="center", fontsize=7)
        left += values
    ax_share.set_yticks(y, rows, fontsize=8)
    ax_share.invert_yaxis()
    ax_share.set_xlim(0, 1)
    ax_share.set_xlabel("share of the token's attention, by role\n(each bar sums to 1)", fontsize=9)
    ax_share.set_ylabel("generated token", fontsize=9)
    ax_share.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, fontsize=8, frameon=False,
                    handlelength=1.2, columnspacing=1.0)

    im = ax_heat.imshow(att.weights, cmap="viridis", aspect="auto", vmin=0)
    ax_heat.set_xticks(range(len(att.labels)), att.labels, rotation=90, fontsize=7)
    ax_heat.set_yticks(y, rows, fontsize=8)
    ax_heat.set_xlabel("region, in the CRB order: targ, dest, then context c1, c2, ...", fontsize=9)
    ax_heat.set_title("by region", fontsize=9)
    ax_heat.set_ylabel("generated token", fontsize=9)
    bar = fig.colorbar(im, ax=ax_heat, fraction=0.04, pad=0.02)
    bar.set_label("cross-attention weight", fontsize=9)
    bar.ax.tick_params(labelsize=8)

    h, w = image.shape[:2]
    ax_scene.imshow(np.clip(image, 0, 1) * 0.6)
    context = np.flatnonzero(att.roles == ROLE_CONTEXT)
    mean = att.weights.mean(axis=0)
    named = sorted(context, key=lambda i: -mean[i])[:top_context]
    for i in range(len(att.labels)):
        role = int(att.roles[i])
        if role == ROLE_CONTEXT and i not in named:
            continue
        x0, y0, x1, y1 = (att.boxes[i] * np.array([w, h, w, h])).tolist()
        colour = ROLE_COLOURS.get(role, CONTEXT_COLOUR)
        ax_scene.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=colour,
                                     linewidth=2.2, linestyle="--" if role == ROLE_DESTINATION else "-"))
        above = y0 > 0.06 * h                      # the name above the box, inside it at the image's top edge
        ax_scene.text(x0, y0 - 2 if above else y0 + 2, att.labels[i], color="black", fontsize=8, ha="left",
                      va="bottom" if above else "top", clip_on=True,
                      bbox={"facecolor": colour, "alpha": 0.85, "pad": 1, "edgecolor": "none"})
    ax_scene.set_xlim(0, w)
    ax_scene.set_ylim(h, 0)
    ax_scene.set_axis_off()
    ax_scene.set_title(f"the scene: targ, dest and the {len(named)} context regions\nwith the most attention "
                       f"over the sentence", fontsize=9)
    which = "mean over heads" if att.head is None else f"head {att.head}"
    fig.suptitle(textwrap.fill(f"“{att.sentence}”: cross-attention of decoder layer {att.layer} ({which})", 120),
                 fontsize=10)
    fig.tight_layout()
    return fig

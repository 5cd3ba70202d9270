"""The encoder's box multi-head attention of one sample (notebook 05): per layer the geometric weight ω_G
(eq. 3) and the combined weight ω (eq. 6) as region × region heatmaps, and the share of ω on each role's keys.

Choices: ω_G is drawn before normalisation, ω as the normalised weight the layer applies, each **averaged over
heads** by default, or one head with ``head=``. Rows are queries, columns keys; padding is dropped. Labels are
``targ``, ``dest``, ``c1``.. in the CRB order (:func:`.attention_viz.region_labels`). :func:`key_role_shares`
gives the numbers the caption under the figure states (:mod:`.figure_captions`): per layer, how much of ω lands
on the target's, the destination's and the context's key columns.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from torch import Tensor

from crt_core.models.base import ROLE_PAD, CaptionModel, FeatureBatch
from crt_core.report.figures.attention_viz import region_labels
from crt_core.report.figures.viz import MAX_HEATMAP_INCHES, heatmap


def encoder_attention(model: CaptionModel, batch: FeatureBatch) -> list[dict[str, np.ndarray]]:
    """Per encoder layer {"geo": ω_G, "weights": ω}, each (H, R_valid, R_valid), of a one-sample batch, plus
    "labels" (the region labels)."""
    if batch.batch_size != 1:
        raise ValueError(f"encoder_attention: expected a one-sample batch, got {batch.batch_size}")
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            state = model.encode(batch, capture_attention=True)
    finally:
        model.train(was_training)
    if "encoder_attention" not in state:
        raise ValueError(f"{type(model).__name__} does not capture encoder attention (a CRT/ORT model does)")
    roles = batch.region_roles[0]
    valid = (roles != ROLE_PAD).nonzero().flatten()
    labels = region_labels(roles[valid].tolist())
    out = []
    for layer in state["encoder_attention"]:
        item: dict[str, Any] = {"labels": labels}
        for name in ("geo", "weights"):
            t: Tensor = layer[name][0].float()                                   # (H, R, R)
            item[name] = t.index_select(1, valid).index_select(2, valid).cpu().numpy()
        out.append(item)
    return out


def key_role_shares(layers: Sequence[Mapping[str, Any]], head: int | None = None) -> pd.DataFrame:
    """Per encoder layer (``layers`` as :func:`encoder_attention` returns them): the share of ω (eq. 6) that
    lands on the target's key column, the destination's and all context columns together, averaged over the
    queries (each query's row sums to 1, so the three add up to 1), heads averaged or head ``head``; and
    ``uniform``, the share one key column would get if every query spread its attention evenly (1 / regions)."""
    out = []
    for i, layer in enumerate(layers):
        labels = list(layer["labels"])
        w = np.asarray(layer["weights"], dtype=float)
        w = w.mean(axis=0) if head is None else w[head]                          # (R, R): queries × keys
        per_key = w.mean(axis=0)                                                 # (R,), mean over queries
        is_context = np.array([label.startswith("c") for label in labels])
        out.append({"layer": i + 1,
                    "target": float(per_key[labels.index("targ")]) if "targ" in labels else float("nan"),
                    "destination": float(per_key[labels.index("dest")]) if "dest" in labels else float("nan"),
                    "context": float(per_key[is_context].sum()), "uniform": 1.0 / len(labels),
                    "regions": len(labels)})
    return pd.DataFrame(out).set_index("layer")


def encoder_attention_figure(layers: Sequence[Mapping[str, Any]], head: int | None = None):
    """For every encoder layer, ω_G (eq. 3) and ω (eq. 6) as heatmaps (rows: queries, columns: keys; axes and
    colour bars labelled), averaged over heads, or head ``head``. Each panel is at most
    ``viz.MAX_HEATMAP_INCHES`` wide. Returns the figure: 2 heatmap axes per layer (plus colour bars)."""
    if not layers:
        raise ValueError("encoder_attention_figure: no layers")
    labels = list(layers[0]["labels"])
    size = min(0.17 * len(labels) + 2.2, MAX_HEATMAP_INCHES)
    fig, axes = plt.subplots(len(layers), 2, figsize=(2 * size + 1.2, size * len(layers)), squeeze=False)
    which = "mean over heads" if head is None else f"head {head}"
    units = {"geo": "ω_G = ReLU(f_em(Λ) W_G), unnormalised", "weights": "ω, attention weight (rows sum to 1)"}
    for i, layer in enumerate(layers):
        for j, (name, symbol) in enumerate((("geo", "ω_G, eq. 3"), ("weights", "ω, eq. 6"))):
            m = layer[name]
            m = m.mean(axis=0) if head is None else m[head]
            heatmap(m, labels, labels, f"layer {i + 1}: {symbol}, {which}", ax=axes[i, j],
                    colorbar_label=units[name])
    fig.tight_layout()
    return fig

"""The readable figures: role-named axes, labelled colour bars, the scene panel and the ablation panels."""
import json

import numpy as np
import pytest

from crt_core.report.figures import ablation_curves_figure, attention_on_scene_figure, role_names, top_keys
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET


def test_role_names_and_top_keys():
    assert role_names([ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_PAD]) == \
        ["target", "destination", "context 1", "context 2"]
    assert top_keys(np.array([[0.1, 0.6, 0.3], [1, 0, 0], [0, 0, 1]]), 0, 2) == [1, 2]


def test_attention_on_scene_figure_labels_axes_and_draws_the_scene():
    rng = np.random.default_rng(0)
    r = 5
    w = rng.random((2, r, r)); w /= w.sum(-1, keepdims=True)
    layer = {"geo": rng.random((2, r, r)), "weights": w}
    xy = rng.random((r, 2)) * 0.6
    boxes = np.concatenate([xy, xy + 0.2], 1)
    roles = np.array([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * (r - 2))
    fig = attention_on_scene_figure(layer, rng.random((40, 50, 3)), boxes, roles, k=2)
    heat = fig.axes[0]
    assert heat.get_xlabel().startswith("key region") and heat.get_ylabel().startswith("query region")
    assert "target" in [t.get_text() for t in heat.get_yticklabels()]
    bars = [a for a in fig.axes if a.get_ylabel() and "ω" in a.get_ylabel() and a not in fig.axes[:3]]
    assert len(bars) == 2
    scene_texts = [t.get_text() for t in fig.axes[2].texts]
    assert sum(t.startswith("#") for t in scene_texts) == 2 and any("destination" in t for t in scene_texts)
    with pytest.raises(ValueError):
        attention_on_scene_figure(layer, rng.random((40, 50, 3)), boxes[:3], roles, k=2)


def test_ablation_curves_one_panel_per_group_with_labels(tmp_path):
    dirs = {}
    for k, c in enumerate("abcdefg"):
        (tmp_path / c / "curves").mkdir(parents=True)
        rows = [{"samples": s, "value": k + s / 100, "selection_metric": "CIDEr-D"} for s in (10, 20)]
        (tmp_path / c / "curves" / "valid.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
        dirs[c] = tmp_path / c
    fig = ablation_curves_figure(dirs)
    assert len(fig.axes) == 2 and all(len(ax.lines) == 4 for ax in fig.axes)
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert "(a) cont" in labels and "(g) cont+dest+targ" in labels
    assert fig.axes[0].get_ylabel() == "valid CIDEr-D"

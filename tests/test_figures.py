"""The readable figures (issue 28): pixel sizes at notebook size, labelled axes and colour bars, legends off the
data, and generated captions that state the numbers they were built from (and a planted wrong one caught)."""
import dataclasses
import json

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats

from crt_core.config import get_profile
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET
from crt_core.report.figures import figure_captions as fc
from crt_core.report.teaching.explain import geometry_model
from crt_core.report.figures.figures import (ablation_curves_figure, attention_on_scene_figure, augmentation_figure,
                                             mean_t_interval, role_names, target_query_row, top_keys)
from crt_core.report.figures.viz import MAX_WIDTH_PX, heatmap, saved_size_px, training_curves
from crt_core.training.checkpoint import save_checkpoint


def colour_bars(fig):
    """The colour-bar axes of ``fig`` (matplotlib marks them with a ``_colorbar`` attribute)."""
    return [ax for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]


def fits_notebook(fig):
    width, height = saved_size_px(fig)
    plt.close(fig)
    return 300 < width <= MAX_WIDTH_PX and height <= 2000


def test_role_names_and_top_keys():
    assert role_names([ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_PAD]) == \
        ["target", "destination", "context 1", "context 2"]
    assert top_keys(np.array([[0.1, 0.6, 0.3], [1, 0, 0], [0, 0, 1]]), 0, 2) == [1, 2]


def test_check_caption_finds_stated_numbers_and_names_the_missing_one():
    text = "Layer 1 puts 78% on the target; layer 2 puts 12% on it. It took 1,234 samples, −3.2 points."
    assert fc.clauses(text) == ["Layer 1 puts 78% on the target", "layer 2 puts 12% on it.",
                                "It took 1,234 samples, −3.2 points."]
    fc.check_caption(text, {"Layer 1": 78, "layer 2": 12, "samples": 1234, "points": -3.2})
    with pytest.raises(fc.CaptionMismatch, match="'layer 2': \\(78"):      # 78 is stated, but for layer 1
        fc.check_caption(text, {"layer 2": 78})
    with pytest.raises(fc.CaptionMismatch, match="subject not named"):
        fc.check_caption(text, {"layer 3": 12})
    with pytest.raises(fc.CaptionMismatch):                              # the subject's own digits do not count
        fc.check_caption(text, {"Layer 1": 1})


def test_heatmap_labels_axes_and_colour_bar_and_stays_small():
    labels = ["targ", "dest"] + [f"c{i}" for i in range(1, 31)]             # the default profile's 32 regions
    fig = heatmap(np.random.default_rng(0).random((32, 32)), labels, labels, "ω_G", colorbar_label="ω_G, ≥ 0")
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("key region") and ax.get_ylabel().startswith("query region")
    assert [bar.get_ylabel() for bar in colour_bars(fig)] == ["ω_G, ≥ 0"]
    assert fits_notebook(fig)
    with pytest.raises(ValueError, match="matrix"):
        heatmap(np.zeros((3, 4)), labels[:3], labels[:3], "bad", colorbar_label="x")


# ---- the encoder's attention on the scene ------------------------------------------------------------------
def scene_layer(r=12, seed=0):
    rng = np.random.default_rng(seed)
    w = rng.random((2, r, r)); w /= w.sum(-1, keepdims=True)
    xy = rng.random((r, 2)) * 0.6
    roles = np.array([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * (r - 2))
    return {"geo": rng.random((2, r, r)), "weights": w}, np.concatenate([xy, xy + 0.2], 1), roles


def test_attention_on_scene_figure_ties_the_targets_row_to_the_scene():
    layer, boxes, roles = scene_layer()
    fig = attention_on_scene_figure(layer, np.random.default_rng(1).random((126, 160, 3)), boxes, roles, k=4)
    scene, bars = fig.axes[0], fig.axes[1]
    assert sorted(t.get_text() for t in scene.texts) == ["#1", "#2", "#3", "#4"]
    assert bars.get_xlabel().startswith("share of the target query's attention") and bars.get_ylabel()
    names = [t.get_text() for t in bars.get_yticklabels()]
    assert len(names) == 5 and names[-1] == "all other 8 keys"
    for container in bars.containers:                                   # ω and the geometry-only share: sum 1
        assert sum(p.get_width() for p in container) == pytest.approx(1.0)
    assert [bar.get_ylabel() for bar in colour_bars(fig)] == ["ω(target → context region), eq. (6)"]
    assert fits_notebook(fig)
    with pytest.raises(ValueError, match="boxes"):
        attention_on_scene_figure(layer, np.zeros((40, 50, 3)), boxes[:3], roles, k=2)


def test_attention_on_scene_caption_states_the_targets_shares():
    layer, _, roles = scene_layer()
    w = layer["weights"].mean(axis=0)[0]                                  # the target's row, heads averaged
    caption = fc.attention_on_scene_caption(layer, roles, k=4)
    fc.check_caption(caption, {"on the target itself": round(100 * w[0]), "on the destination": round(100 * w[1]),
                               "context regions": round(100 * w[2:].sum()),
                               "Its heaviest key is": round(w.max(), 2)})
    g = layer["geo"].mean(axis=0)[0]
    assert target_query_row(layer, roles)["geometry"] == pytest.approx(g / g.sum())
    planted = {**layer, "weights": layer["weights"][:, ::-1]}             # another row order: other numbers
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(fc.attention_on_scene_caption(planted, roles, k=4),
                         {"on the target itself": round(100 * w[0]), "on the destination": round(100 * w[1])})


# ---- curves ------------------------------------------------------------------------------------------------
def write_run(folder, valid, loss=None, method="crt", stop="patience", model=None):
    (folder / "curves").mkdir(parents=True)
    (folder / "curves" / "valid.jsonl").write_text("\n".join(json.dumps(r) for r in valid))
    if loss is not None:
        (folder / "curves" / "loss.jsonl").write_text("\n".join(json.dumps(r) for r in loss))
    (folder / "summary.json").write_text(json.dumps({"stop_reason": stop}))
    (folder / "config.json").write_text(json.dumps({"method": method, "profile": {"model": model or {}}}))
    return folder


def test_ablation_curves_start_at_zero_with_legends_off_the_data(tmp_path):
    dirs = {}
    for k, c in enumerate("abcdefg"):
        rows = [{"samples": s, "value": 10 * k + s / 1000, "selection_metric": "CIDEr-D"}
                for s in (5000, 20000, 30000)]
        dirs[c] = write_run(tmp_path / c, rows, stop="patience" if c in "ag" else "epoch_cap")
    fig = ablation_curves_figure(dirs, seed=0)
    curves = [[ln for ln in ax.lines if not ln.get_label().startswith("_")] for ax in fig.axes]
    assert len(fig.axes) == 2 and all(len(c) == 4 for c in curves)
    markers = [ln.get_marker() for ln in fig.axes[0].lines if ln.get_label().startswith("_")]
    assert sorted(markers) == sorted(["*"] * 4 + ["s", "^", "^", "s"])   # best of each; (a), (g) patience; (b), (c) cap
    for ax in fig.axes:
        assert ax.get_xlim()[0] == 0 and ax.get_xlim()[1] == pytest.approx(30000 * 1.02)
        assert not ax.texts                                        # no end-of-line labels to collide
        legend = ax.get_legend()
        assert legend.get_bbox_to_anchor().y1 < ax.get_window_extent().y0   # below the panel, off the data
        assert "seed 0" in ax.get_title()
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["(a) cont", "(b) dest", "(c) targ", "(g) cont+dest+targ", "the checkpoint it kept (best "
                      "validation)", "stopped on its patience rule (plateau)", "stopped on its epoch cap"]
    assert fig.axes[0].get_ylabel() == "valid CIDEr-D"
    assert fits_notebook(fig)
    caption = fc.ablation_curves_caption(dirs, 0)
    fc.check_caption(caption, {f"({c})": 10 * k + 30 for k, c in enumerate("abcdefg")})
    assert "Seed 0 only" in str(caption)
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {"(g)": 61.0})
    with pytest.raises(fc.CaptionMismatch):                              # (b)'s number, stated for (b) only
        fc.check_caption(caption, {"(g)": 40.0})


def test_training_curves_say_the_seed_and_what_abens_dashed_loss_adds(tmp_path):
    valid = [{"samples": s, "value": v, "selection_metric": "CIDEr-D"} for s, v in ((900, 5.0), (1800, 20.0))]
    loss = [{"samples": s, "loss": 40.0 - s / 100, "caption_loss": 40.0 - s / 100, "aux_loss": 0.0}
            for s in (150, 300, 1800)]
    aben_loss = [{**r, "loss": r["caption_loss"] + 30.0, "aux_loss": 30.0} for r in loss]
    dirs = {"crt": write_run(tmp_path / "crt", valid, loss),
            "aben": write_run(tmp_path / "aben", valid, aben_loss, method="aben", model={"aben_att_loss": 1.0})}
    fig = training_curves(dirs, seed=0)
    ax_loss, ax_val = fig.axes
    assert len(ax_loss.lines) == 3 and ax_loss.lines[-1].get_linestyle() == "--"   # crt, aben, aben's total
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:2] == ["crt", "aben"] and "attention-branch loss (model.aben.att_loss = 1.0)" in labels[2]
    assert "eq. 13" in ax_loss.get_ylabel() and ax_val.get_ylabel() == "valid CIDEr-D"
    assert ax_loss.get_xlim()[0] == 0 and "seed 0 only" in fig._suptitle.get_text()
    assert fits_notebook(fig)
    caption = fc.training_curves_caption(dirs, 0)
    tail = aben_loss[-1]
    fc.check_caption(caption, {"caption loss (solid) is": tail["caption_loss"], "its total (dashed)": tail["loss"],
                               "Best valid CIDEr-D": 20.0, "Seed": 0})
    assert "attention-branch loss" in str(caption) and "crt's training loss" not in str(caption)
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {"its total (dashed)": tail["loss"] + 1.0})


# ---- augmentation ------------------------------------------------------------------------------------------
def augmentation_rows():
    rows = []
    for arm, target in (("train", (53.0, 54.2, 53.5)), ("train + CRT-augmented", (59.1, 60.0, 59.4))):
        for seed, t in enumerate(target):
            rows.append({"training set": arm, "seed": seed, "test target accuracy": t,
                         "test dest accuracy": 96.8 + 0.1 * seed})
    return pd.DataFrame(rows)


def test_mean_t_interval_is_scipys():
    x = np.array([53.0, 54.2, 53.5])
    mean, low, high = mean_t_interval(x)
    assert (low, high) == pytest.approx(stats.t.interval(0.95, 2, loc=x.mean(), scale=stats.sem(x)))
    assert np.isnan(mean_t_interval([1.0])[1])
    with pytest.raises(ValueError, match="finite"):
        mean_t_interval([1.0, float("nan")])


def test_augmentation_figure_shows_a_few_points_with_intervals():
    df = augmentation_rows()
    fig = augmentation_figure(df)
    target, dest = fig.axes
    assert target.get_ylim()[0] > 40 and dest.get_ylim()[0] > 90       # not from 0: the differences show
    assert target.get_ylabel() == "listener test target accuracy (%)"
    assert len(target.lines) >= 3                                       # one joined line per seed
    assert len(target.containers) == 2                                  # mean ± interval per training set
    assert fits_notebook(fig)
    caption = fc.augmentation_caption(df)
    mean, low, high = mean_t_interval([59.1, 60.0, 59.4])
    arm = "train + CRT-augmented"
    for value in (mean, low, high):
        fc.check_caption(caption, {arm: round(value, 1)})
    fc.check_caption(caption, {"The means differ by at most": round(mean - np.mean([53.0, 54.2, 53.5]), 1)})
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {arm: round(np.mean([53.0, 54.2, 53.5]), 1)})    # train's mean, not this arm's
    assert "beyond 0-100" not in str(caption)


def test_augmentation_intervals_beyond_the_accuracy_range_are_cut_and_said():
    df = augmentation_rows()
    df = df[df["seed"] < 2].copy()                                      # 2 seeds: a wide t-interval
    df.loc[df["seed"] == 0, "test dest accuracy"] = 99.0
    df.loc[df["seed"] == 1, "test dest accuracy"] = 90.0
    fig = augmentation_figure(df)
    assert fig.axes[1].get_ylim()[1] == 100.0 and fig.axes[0].get_ylim()[0] >= 0.0
    plt.close(fig)
    caption = fc.augmentation_caption(df)
    fc.check_caption(caption, {"of the intervals reach beyond": 2, "With": 2})


# ---- notebook 02's model -----------------------------------------------------------------------------------
def test_geometry_model_loads_a_trained_checkpoint_or_says_it_is_untrained(tmp_path):
    cfg = get_profile("smoke")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, vocab_size=20, feat_dim=8))
    model, source, trained = geometry_model(cfg, 20, 8, tmp_path / "missing" / "best.pt", seed=0)
    assert not trained and "UNTRAINED" in source and "no trained checkpoint" in source
    torch.manual_seed(5)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p))                                   # "trained": other weights
    save_checkpoint(tmp_path / "run" / "best.pt", {"config": cfg.to_dict(), "model": model.state_dict(), "step": 7})
    loaded, source, trained = geometry_model(cfg, 20, 8, tmp_path / "run" / "best.pt", seed=0)
    assert trained and "step 7" in source
    assert torch.equal(loaded.encoder.layers[0].attn.w_g.weight, model.encoder.layers[0].attn.w_g.weight)
    _, source, trained = geometry_model(cfg, 21, 8, tmp_path / "run" / "best.pt", seed=0)
    assert not trained and "vocabulary 20" in source                      # does not fit this data: says why


def test_geometry_caption_states_zeros_and_the_change_from_initialisation():
    rng = np.random.default_rng(0)
    g = np.maximum(rng.normal(size=(6, 6)), 0)
    labels = ["targ", "dest", "c1", "c2", "c3", "c4"]
    caption = fc.geometry_caption("ω_G is the trained CRT's.", g, labels, initial=g + 0.01 * rng.random((6, 6)))
    fc.check_caption(caption, {"pairs have ω_G": round(100 * (g <= 0).mean()), "is largest for": round(g[0].max(), 2)})
    assert "nearly as initialised" in str(caption)
    other = fc.geometry_caption("x", g, labels, initial=rng.random((6, 6)))
    assert "reshaped" in str(other)
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {"pairs have ω_G": round(100 * (g <= 0).mean()) + 7})

"""Notebook 05's figure functions on a random tiny CRT over a tiny synthetic scene set, and the pick rule on
crafted per-sample scores."""
import json

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from crt_core.report.figures import figure_captions as fc
from crt_core.report.figures.attention_viz import (Pick, SampleVerdict, TokenAttention, load_predictions,
                                                   per_sample_cider, pick_examples, qualitative_figure, region_labels,
                                                   token_attention, token_attention_figure, verdicts)
from crt_core.report.figures.encoder_viz import encoder_attention, encoder_attention_figure, key_role_shares
from crt_core.report.figures.viz import MAX_WIDTH_PX, saved_size_px
from crt_core.report.figures.explorer import explorer, render_query, sample_batch
from crt_core.evaluation.predictions import PredictionsError
from crt_core.config import get_profile
from crt_core.data.bins import quadrant_bins
from crt_core.data.records import ref_key
from crt_core.data.vocab import Vocabulary
from crt_core.bench.feature_cache import make_synthetic_scenes
from crt_core.features import FeatureStore, ImageFeatures
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET

FEAT_DIM = 8
SENTENCES = ["move the red can to the top left box", "put the blue bottle in the lower right bin"]


def v(key, cider, gold="tl", parsed="tl", ambiguous=False, identifies=None, error=None, spatial=()):
    return SampleVerdict(key, cider, gold, parsed, ambiguous, identifies, error, f"{error}: planted" if error else "",
                         spatial)


# ---- the pick rule ---------------------------------------------------------------------------------------------

def test_picks_two_kinds_of_success_and_one_failure_from_different_images():
    items = [v("1.png#0", 90.0), v("1.png#1", 80.0, ambiguous=True, identifies=True),
             v("2.png#0", 70.0, ambiguous=True, identifies=True), v("2.png#1", 75.0, ambiguous=True, identifies=False),
             v("3.png#0", 60.0), v("4.png#0", 5.0, parsed="br"), v("5.png#0", 1.0, parsed=None),
             v("6.png#0", 0.5)]
    picks = pick_examples(items)
    assert [p.kind for p in picks] == ["success (no look-alike)", "success (look-alike)", "failure"]
    # 1.png#1 loses: same image as 1.png#0; 2.png#1 scores higher but does not identify its target
    assert [p.key for p in picks] == ["1.png#0", "2.png#0", "5.png#0"]
    assert [p.is_success for p in picks] == [True, True, False]
    assert "singles its target out with no spatial referring expression" in picks[1].label
    assert len({p.image_file for p in picks}) == 3
    # titles give the rank among the samples, never the per-sample CIDEr-D itself (no fixed scale)
    assert [(p.rank, p.of) for p in picks] == [(1, 8), (4, 8), (7, 8)]
    assert "rank 1 of 8" in picks[0].label and "90.0" not in picks[0].label and "CIDEr-D 90" not in picks[0].label
    caption = fc.qualitative_caption(picks)
    fc.check_caption(caption, {"test samples": 8, "1.png#0 is rank": 1, "2.png#0 is rank": 4, "5.png#0 is rank": 7})
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {"1.png#0 is rank": 90.0})


def test_look_alike_panel_says_when_no_output_identifies_its_target():
    items = [v("1.png#0", 90.0), v("2.png#0", 80.0, ambiguous=True, identifies=False),
             v("3.png#0", 70.0, ambiguous=True), v("4.png#0", 5.0, parsed="br")]
    picks = pick_examples(items)
    assert picks[1].kind == "look-alike, not identified" and picks[1].is_success is False
    assert picks[1].key == "2.png#0" and "no success singles its target out" in picks[1].label


def test_success_needs_the_right_destination_and_a_score_at_the_threshold():
    items = [v("1.png#0", 99.0, parsed="tr"), v("2.png#0", 40.0), v("3.png#0", 10.0), v("4.png#0", 0.0, parsed=None)]
    picks = pick_examples(items, success_min=30.0)
    assert picks[0].key == "2.png#0" and picks[0].is_success
    # no second success reaches 30: the slot is filled and says it is not a success
    assert picks[1].kind == "best available" and picks[1].is_success is None
    assert picks[1].label.startswith("best available, not a success")
    assert picks[2].key == "4.png#0" and picks[2].kind == "failure"


def test_without_any_destination_error_the_failure_slot_says_so():
    picks = pick_examples([v("1.png#0", 50.0), v("2.png#0", 20.0), v("3.png#0", 3.0)], success_min=10.0)
    assert picks[-1].key == "3.png#0" and picks[-1].is_success is None
    assert "not a failure" in picks[-1].label and picks[-1].kind != "failure"   # not called a failure
    assert fc.qualitative_title(picks) == ("What the 3 panels are: 2 successes, no failure (the error checker finds "
                                           "none)")
    assert "not a failure" in fc.qualitative_caption(picks).sentences[-1]


def test_the_failure_is_an_error_by_the_checker_of_the_most_serious_category_found():
    items = [v("1.png#0", 90.0, error="correct"), v("2.png#0", 80.0, ambiguous=True, identifies=True, error="correct"),
             v("3.png#0", 60.0, error="STE"), v("4.png#0", 40.0, error="correct"), v("5.png#0", 1.0, error="O"),
             v("6.png#0", 0.5, error="correct")]
    picks = pick_examples(items)
    # the lowest CIDEr-D sample (6) is correct by the checker and the O (5) is less serious than the STE (3)
    assert picks[-1].key == "3.png#0" and picks[-1].kind == "failure" and picks[-1].is_success is False
    assert "serious target error (STE; STE: planted)" in picks[-1].label
    caption = fc.qualitative_caption(picks)
    assert caption.title == "What the 3 panels are: 2 successes, 1 failure (STE)"
    assert "a failure, a serious target error (STE) by the error checker" in caption.sentences[-1]


def test_a_success_has_no_error_by_the_checker_and_a_lookalike_success_says_where_first():
    items = [v("1.png#0", 99.0, error="MTE"), v("2.png#0", 90.0, error="correct"),
             v("3.png#0", 85.0, ambiguous=True, identifies=True, error="correct"),
             v("4.png#0", 70.0, ambiguous=True, identifies=True, error="correct", spatial=("position",)),
             v("5.png#0", 1.0, error="DE")]
    picks = pick_examples(items, success_min=10.0)
    assert picks[0].key == "2.png#0"              # 1.png#0 scores higher, but the checker finds an MTE
    assert picks[1].key == "4.png#0" and "with a spatial referring expression (position)" in picks[1].label
    assert "with a spatial referring expression (position)" in fc.qualitative_caption(picks).sentences[2]
    assert picks[2].key == "5.png#0" and picks[2].error == "DE"


def test_pick_rule_rejects_nan_and_empty():
    with pytest.raises(ValueError, match="non-finite"):
        pick_examples([v("1.png#0", float("nan"))])
    with pytest.raises(ValueError, match="no samples"):
        pick_examples([])


def test_verdicts_parse_destinations_and_read_ambiguity(tmp_path):
    scenes = make_synthetic_scenes(tmp_path, n_images=1, n_objects=2)
    scenes[0].objects[1].extra["synthetic"] = {"ambiguous": True}
    preds = {ref_key("1.png", 0): {"key": "1.png#0", "dest_box": "tl", "prediction": SENTENCES[0],
                                   "references": [SENTENCES[0]]},
             ref_key("1.png", 1): {"key": "1.png#1", "dest_box": "tl", "prediction": SENTENCES[1],
                                   "references": ["grab the green cup and put it in the top left corner"]}}
    out = {x.key: x for x in verdicts(preds, scenes)}
    assert out["1.png#0"].dest_ok and not out["1.png#0"].ambiguous
    assert out["1.png#1"].dest_parsed == "br" and out["1.png#1"].ambiguous
    # the project's error checker: the wrong bin is a DE (no metadata here, so only DE and O are decidable)
    assert out["1.png#0"].error == "correct" and not out["1.png#0"].failed
    assert out["1.png#1"].error == "DE" and out["1.png#1"].failed and "asked for tl" in out["1.png#1"].error_reason
    cider = per_sample_cider({k: r["prediction"] for k, r in preds.items()},
                             {k: r["references"] for k, r in preds.items()})
    assert cider["1.png#0"] > cider["1.png#1"]


def test_load_predictions_names_file_line_and_field(tmp_path):
    path = tmp_path / "predictions.jsonl"
    good = {"key": "1.png#0", "dest_box": "tl", "prediction": "x", "references": ["y"]}
    path.write_text(json.dumps(good) + "\n" + json.dumps({**good, "key": "1.png#1", "dest_box": "up"}) + "\n")
    with pytest.raises(PredictionsError, match=r"predictions.jsonl: line 2: field 'dest_box'"):
        load_predictions(path)
    path.write_text(json.dumps(good) + "\n" + json.dumps({k: good[k] for k in ("key", "dest_box")}) + "\n")
    with pytest.raises(PredictionsError, match=r"line 2: field 'prediction' is missing"):
        load_predictions(path)
    path.write_text(json.dumps(good) + "\n")
    assert load_predictions(path)["1.png#0"]["prediction"] == "x"


# ---- figures on a random tiny CRT -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("attviz")
    scenes = make_synthetic_scenes(folder, n_images=2, n_objects=5, width=160, height=126)
    g = torch.Generator().manual_seed(0)
    bins = quadrant_bins(0, 0, 160, 126)
    codes = ("tl", "tr", "bl", "br")
    images = {}
    for s in scenes:
        n = len(s.objects)
        obj_boxes = torch.tensor([o.bbox.normalised(160, 126) for o in s.objects], dtype=torch.float32)
        bin_boxes = torch.tensor([bins[c].normalised(160, 126) for c in codes], dtype=torch.float32)
        images[s.image_file] = ImageFeatures(160, 126, torch.randn(n, FEAT_DIM, generator=g), obj_boxes,
                                             torch.randn(4, FEAT_DIM, generator=g), bin_boxes)
    store = FeatureStore(images, scenes, max_context=4, provenance={"feat_dim": FEAT_DIM})
    vocab = Vocabulary.build(SENTENCES)
    cfg = get_profile("smoke").model
    cfg.feat_dim, cfg.vocab_size, cfg.max_regions, cfg.n_enc_layers, cfg.n_dec_layers = FEAT_DIM, len(vocab), 6, 2, 2
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    return {"scenes": scenes, "store": store, "vocab": vocab, "model": model, "bins": bins}


def test_region_labels_follow_the_crb_order():
    roles = [ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_PAD]
    assert region_labels(roles) == ["targ", "dest", "c1", "c2"]


def test_token_attention_is_a_distribution_per_token(tiny):
    batch = sample_batch(tiny["store"], "1.png", 0)
    att = token_attention(tiny["model"], batch, tiny["vocab"], max_len=6)
    assert att.weights.shape == (len(att.tokens), 6)          # 1 + 1 + 4 context regions, no padding
    assert att.labels[:2] == ["targ", "dest"] and att.layer == 2 and att.head is None
    np.testing.assert_allclose(att.weights.sum(axis=1), 1.0, atol=1e-5)
    shares = att.shares()
    np.testing.assert_allclose(shares.sum(axis=1).to_numpy(), 1.0, atol=2e-3)
    one_head = token_attention(tiny["model"], batch, tiny["vocab"], max_len=6, layer=0, head=1)
    assert one_head.layer == 1 and one_head.tokens == att.tokens
    fig = token_attention_figure(np.zeros((126, 160, 3)), att)
    assert len(fig.axes) == 4                                    # shares, heatmap, scene, the heatmap's bar
    plt.close(fig)


def test_changing_the_destination_swaps_region_1(tiny):
    store = tiny["store"]
    dest = store.scenes["1.png"].objects[0].dest_box
    other = next(c for c in ("tl", "tr", "bl", "br") if c != dest)
    a, b = sample_batch(store, "1.png", 0), sample_batch(store, "1.png", 0, other)
    assert torch.equal(a.region_feats[0, 0], b.region_feats[0, 0])
    assert torch.equal(b.region_boxes[0, 1], store.images["1.png"].bin_boxes[("tl", "tr", "bl", "br").index(other)])
    assert not torch.equal(a.region_feats[0, 1], b.region_feats[0, 1])
    with pytest.raises(ValueError, match="dest must be one of"):
        sample_batch(store, "1.png", 0, "up")


def crafted_attention(weights, roles):
    """A TokenAttention with the given (T, R) weights and roles, boxes on a grid."""
    t, r = weights.shape
    xy = np.stack([np.linspace(0, 0.7, r), np.linspace(0.1, 0.6, r)], 1)
    return TokenAttention(tokens=[f"w{k}" for k in range(t)], weights=weights,
                          boxes=np.concatenate([xy, xy + 0.2], 1), roles=np.asarray(roles),
                          labels=region_labels(roles), sentence="a crafted sentence")


def test_token_attention_figure_sums_the_context_and_labels_its_axes():
    roles = [ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * 28
    w = np.full((10, 30), 0.6 / 28)
    w[:, 0], w[:, 1] = 0.3, 0.1
    w[3] = np.r_[0.9, 0.05, np.full(28, 0.05 / 28)]               # token 4 looks at the target
    fig = token_attention_figure(np.zeros((126, 160, 3)), crafted_attention(w, roles))
    shares, heat, scene, bar = fig.axes
    assert shares.get_xlabel().startswith("share of the token's attention") and shares.get_ylabel()
    assert [t.get_text() for t in shares.get_legend().get_texts()] == ["target", "destination", "context"]
    context_bars = shares.containers[2]
    assert context_bars[0].get_width() == pytest.approx(0.6)        # the context's 60% shows, summed
    assert heat.get_xlabel().startswith("region") and bar.get_ylabel() == "cross-attention weight"
    assert {t.get_text() for t in scene.texts} >= {"targ", "dest"}
    width, _ = saved_size_px(fig)
    plt.close(fig)
    assert width <= MAX_WIDTH_PX


def test_token_attention_caption_states_the_shares():
    roles = [ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * 4
    w = np.array([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1], [0.1, 0.7, 0.05, 0.05, 0.05, 0.05]])
    caption = fc.token_attention_caption(crafted_attention(w, roles))
    fc.check_caption(caption, {"to the target": 30, "to the destination": 40, "context regions together": 30,
                               "to any one of them": 7.5, "The target's share peaks": 50,
                               "the destination's at": 70})
    assert "'w0' (50%)" in str(caption) and "'w1' (70%)" in str(caption)
    with pytest.raises(fc.CaptionMismatch):
        fc.check_caption(caption, {"to the target": 63})
    assert "large only in sum" in str(caption)
    one = np.array([[0.2, 0.1, 0.6, 0.05, 0.03, 0.02]])            # one context region takes most of it
    assert "c1 takes much of the context's share" in str(fc.token_attention_caption(crafted_attention(one, roles)))


def test_key_role_shares_and_the_encoder_caption():
    labels = ["targ", "dest", "c1", "c2"]
    to_target = np.zeros((1, 4, 4)); to_target[..., 0] = 1.0       # layer 1: every query reads the target
    even = np.full((1, 4, 4), 0.25)
    layers = [{"weights": to_target, "geo": even, "labels": labels}, {"weights": even, "geo": even, "labels": labels}]
    table = key_role_shares(layers)
    assert table.loc[1, ["target", "destination", "context"]].tolist() == [1.0, 0.0, 0.0]
    assert table.loc[2, ["target", "destination", "context"]].tolist() == [0.25, 0.25, 0.5]
    assert (table[["target", "destination", "context"]].sum(axis=1) == 1.0).all()
    caption = fc.encoder_attention_caption(layers)
    expected = {"Layer 1": 100, "Layer 2": 50, "an even spread gives one column": 25,
                "bright target column in layer 1's ω": 100, "times an even share": 4}
    fc.check_caption(caption, expected)
    with pytest.raises(fc.CaptionMismatch):                  # the layers swapped: the same numbers, misplaced
        fc.check_caption(fc.encoder_attention_caption(layers[::-1]), {"Layer 1": 100})
    flat = fc.encoder_attention_caption(layers[1:])                # an even spread: no bright column to look for
    assert "No layer singles out the target's column" in str(flat) and "Look for" not in str(flat)


def test_encoder_figure_has_two_heatmaps_per_layer(tiny):
    layers = encoder_attention(tiny["model"], sample_batch(tiny["store"], "2.png", 1))
    assert len(layers) == 2 and layers[0]["weights"].shape == (2, 6, 6)
    np.testing.assert_allclose(layers[0]["weights"].sum(axis=-1), 1.0, atol=1e-5)    # ω is a softmax over keys
    assert (layers[0]["geo"] >= 0).all()                                               # ω_G is a ReLU
    fig = encoder_attention_figure(layers, head=0)
    heatmaps = [ax for ax in fig.axes if ax.images]
    assert len(heatmaps) == 4
    assert all(ax.get_xlabel().startswith("key region") and ax.get_ylabel().startswith("query region")
               for ax in heatmaps)
    bars = [ax.get_ylabel() for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]
    assert len(bars) == 4 and all(bars) and any(b.startswith("ω_G") for b in bars)
    plt.close(fig)
    many = [{k: (np.ones((2, 32, 32)) / 32 if k != "labels" else [f"region {i}" for i in range(32)])
             for k in ("geo", "weights", "labels")}] * 4            # the default profile's 32 regions, 4 layers
    fig = encoder_attention_figure(many)
    width, _ = saved_size_px(fig)                                     # as save_figure writes it
    plt.close(fig)
    assert 1000 < width <= MAX_WIDTH_PX


def test_qualitative_figure_one_panel_per_pick_with_every_sentence(tiny):
    scenes = tiny["scenes"]
    keys = ["1.png#0", "2.png#3", "2.png#4"]
    picks = [Pick(k, "failure", False, f"pick {k}", 1.0, "tl", None) for k in keys]
    preds = {"ABEN": {k: f"aben sentence {k}" for k in keys},
             "CRT": {k: {"prediction": f"crt sentence {k}"} for k in keys}}
    fig = qualitative_figure(scenes, picks, preds, tiny["bins"])
    assert len(fig.axes) == 3
    texts = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    for k in keys:
        assert f"aben sentence {k}" in texts and f"crt sentence {k}" in texts
    assert "Reference: move object 0" in texts
    plt.close(fig)
    with pytest.raises(KeyError, match="no prediction for '2.png#4'"):
        qualitative_figure(scenes, picks, {"CRT": {k: "x" for k in keys[:2]}}, tiny["bins"])


def test_explorer_degrades_without_ipywidgets(tiny, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_widgets(name, *args, **kwargs):
        if name == "ipywidgets":
            raise ImportError("no ipywidgets")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_widgets)
    out = explorer(tiny["model"], tiny["store"], tiny["vocab"], tiny["scenes"], max_len=5)
    assert out is None
    printed = capsys.readouterr().out
    assert "static rendering: 1.png object 0" in printed and "interactive" in printed


def test_explorer_builds_a_widget_and_render_query_follows_the_destination(tiny):
    pytest.importorskip("ipywidgets")
    w = explorer(tiny["model"], tiny["store"], tiny["vocab"], tiny["scenes"], max_len=5)
    assert w is not None and len(w.children) == 3
    q = render_query(tiny["model"], tiny["store"], tiny["vocab"], tiny["scenes"][1], 2, max_len=5, dest="br")
    assert q.dest == "br" and len(q.figure.axes) == 4
    plt.close("all")


def test_explorer_is_static_under_the_main_job(tiny, monkeypatch, capsys):
    """crt reproduce sets CRT_HEADLESS=1: the explorer then returns no widget, so no widget state is saved."""
    monkeypatch.setenv("CRT_HEADLESS", "1")
    assert explorer(tiny["model"], tiny["store"], tiny["vocab"], tiny["scenes"], max_len=5) is None
    assert "interactive=False" in capsys.readouterr().out


def _two_runs(monkeypatch, ours, theirs):
    """lookalike_comparison on hand-made verdicts: {key: (cider, ambiguous, identifies)} per run."""
    from crt_core.report.figures import attention_viz as av
    from crt_core.report.figures.lookalike_panel import lookalike_comparison

    table = {"ours": ours, "theirs": theirs}
    monkeypatch.setattr(av, "verdicts", lambda preds, scenes: [
        v(k, c, ambiguous=a, identifies=i) for k, (c, a, i) in sorted(table[preds["run"]].items())])

    class Preds(dict):
        pass
    a, b = Preds({k: {} for k in ours}), Preds({k: {} for k in theirs})
    a["run"], b["run"] = "ours", "theirs"
    return lookalike_comparison(a, b, [])


def test_the_lookalike_panel_takes_a_target_only_the_variant_singles_out(monkeypatch):
    from crt_core.report.figures.figure_captions import check_caption, lookalike_caption

    ours = {"1.png#0": (50.0, True, True), "2.png#0": (90.0, True, True), "3.png#0": (70.0, True, True),
            "4.png#0": (99.0, False, None), "5.png#0": (10.0, True, False)}
    theirs = {"1.png#0": (40.0, True, False), "2.png#0": (80.0, True, True), "3.png#0": (60.0, True, False),
              "4.png#0": (99.0, False, None), "5.png#0": (10.0, True, True)}
    c = _two_runs(monkeypatch, ours, theirs)
    assert (c.targets, c.ours_only, c.theirs_only, c.both) == (4, 2, 1, 1)
    assert c.pick.key == "3.png#0" and "this run only" in c.pick.kind       # 70 > 50; 2.png#0 both single out
    assert (c.pick.rank, c.pick.of) == (3, 5)
    caption = lookalike_caption(c, "variant", "faithful")
    text = " ".join(caption.sentences)
    assert "Of the 4 look-alike test targets, the variant sentence singles out the target for 3 (2 of them" in text
    assert "the faithful sentence for 2 (1 where the variant one does not)" in text and "3.png#0" in text
    check_caption(caption, {"targets": 4})


def test_the_lookalike_panel_falls_back_to_one_both_single_out_then_to_none(monkeypatch):
    both = {"1.png#0": (50.0, True, True), "2.png#0": (60.0, True, False)}
    c = _two_runs(monkeypatch, both, {"1.png#0": (1.0, True, True), "2.png#0": (1.0, True, False)})
    assert c.pick.key == "1.png#0" and "both" in c.pick.kind and c.ours_only == 0
    none = {"1.png#0": (50.0, True, False)}
    c = _two_runs(monkeypatch, none, {"1.png#0": (50.0, True, True)})
    assert c.pick is None and c.targets == 1 and c.theirs_only == 1
    from crt_core.report.figures.figure_captions import lookalike_caption
    text = " ".join(lookalike_caption(c, "variant", "faithful").sentences)
    assert "the faithful sentence for 1 (1 where" in text                     # the other run's hit is stated ...
    assert text.endswith("The variant sentence singles out no look-alike target, so there is no panel to show.")


def test_the_lookalike_comparison_refuses_runs_over_different_objects():
    from crt_core.report.figures.lookalike_panel import lookalike_comparison

    with pytest.raises(ValueError, match="different"):
        lookalike_comparison({"1.png#0": {}}, {"2.png#0": {}}, [])


# ---- reading the attention: the sum by role against the heaviest single region -------------------------------

def _planted_attention(bin_row):
    """7 tokens over [targ, dest, c1..c28]; the bin words 'left' and 'box' get ``bin_row``, the others look at the
    target."""
    from crt_core.report.figures.attention_viz import region_labels

    roles = np.array([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * 28)
    other = np.r_[0.9, 0.05, np.full(28, 0.05 / 28)]
    tokens = ["move", "the", "tape", "to", "the", "left", "box"]
    weights = np.stack([bin_row if t in ("left", "box") else other for t in tokens])
    return TokenAttention(tokens, weights, np.zeros((30, 4)), roles, region_labels(roles),
                          "move the tape to the left box")


def test_the_bin_sentence_compares_regions_not_sums_when_they_disagree():
    from crt_core.report.prose.attention_reading import attention_takeaways, read_attention
    from crt_core.report.prose.sentence_check import unsupported_numbers

    spread = _planted_attention(np.r_[0.0, 0.3, np.full(28, 0.7 / 28)])    # context 70% in sum, 2.5% per region
    reading = read_attention(spread, [5, 6])
    assert reading.most_in_sum == "context" and reading.most_per_region == "destination"
    text = attention_takeaways(spread, []).sentences[2]
    assert "Per region the destination holds the most" in text and "looked most at the context" not in text
    assert "the context's larger sum is spread over its 28 regions" in text
    assert unsupported_numbers(text, spread.weights.ravel().tolist(), [0.3, 0.7, 0.7 / 28, 28]) == []
    one = np.r_[0.0, 0.3, np.full(28, 0.2 / 27)]
    one[4] = 0.5                                                              # c3 alone outweighs the destination
    text = attention_takeaways(_planted_attention(one), []).sentences[2]
    assert "looked most at the context region c3, not at the destination" in text
    assert attention_takeaways(spread, []).sentences[3] == "At 'left' the destination holds 30% of the attention."


def test_most_attended_reads_the_unrounded_weights():
    att = _planted_attention(np.r_[0.0, 0.3, np.full(28, 0.7 / 28)])
    assert att.most_attended(ROLE_TARGET) == "move" and att.most_attended(ROLE_DESTINATION) == "left"

"""Disambiguation diagnostics on hand-made scenes: spatial shares for look-alike and other targets, the kinds of
expression, whether they are true, and whether the description fits the target."""
from __future__ import annotations

import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.disambiguation import disambiguation_scores, spatial_lookalike_references
from crt_core.evaluation.identification import describes_target, spatial_expression_kinds


def _obj(x: float, y: float, category: str, colours: list[str], bin_code: str, ambiguous: bool) -> SceneObject:
    meta = {"category": category, "colours": colours, "bin": bin_code, "ambiguous": ambiguous}
    return SceneObject(BBox(x, y, 40, 40), "tr", [f"move the {colours[0]} {category} to the top right box"],
                       extra={"synthetic": meta})


@pytest.fixture()
def scene() -> Scene:
    # 0, 1: two red cans side by side in the bottom left bin (look-alikes); 2: a yellow bottle right of can 1;
    # 3: a green cup alone in the top left bin
    return Scene("1.png", [_obj(100, 400, "can", ["red"], "bl", True), _obj(200, 400, "can", ["red"], "bl", True),
                           _obj(250, 400, "bottle", ["yellow"], "bl", False),
                           _obj(100, 100, "cup", ["green"], "tl", False)])


def _metas(scene):
    return [o.extra["synthetic"] for o in scene.objects]


@pytest.mark.parametrize("sentence, kinds", [
    ("move the red can to the top right box", []),
    ("move the left red can to the top right box", ["position"]),
    ("move the red can next to the yellow bottle to the top right box", ["neighbour"]),
    ("move the red can in the bottom left box to the top right box", ["source bin"]),
    ("move the thing to the top right box", []),
])
def test_kinds_of_spatial_expression(scene, sentence, kinds):
    assert spatial_expression_kinds(sentence, _metas(scene)) == kinds


def test_the_description_fits_the_target_or_not(scene):
    metas = _metas(scene)
    assert describes_target("move the red can to the top right box", metas, 0)
    assert not describes_target("move the blue can to the top right box", metas, 0)
    assert not describes_target("move the red cup to the top right box", metas, 0)
    assert not describes_target("move the thing to the top right box", metas, 0)


def test_shares_kinds_and_truth_over_a_run(scene):
    preds = {"1.png#0": "move the left red can to the top right box",                  # true position
             "1.png#1": "move the red can next to the yellow bottle to the top right box",   # true neighbour
             "1.png#2": "move the yellow bottle next to the blue can to the top right box",   # no such neighbour
             "1.png#3": "move the green cup to the top right box"}
    out = disambiguation_scores(preds, [scene])
    assert out["lookalike_targets"] == 2 and out["other_targets"] == 2
    assert out["spatial_share_lookalike"] == 100.0 and out["spatial_share_other"] == 50.0
    assert out["spatial_ratio"] == 2.0
    assert (out["spatial_kind_source_bin"], out["spatial_kind_position"], out["spatial_kind_neighbour"]) == (0, 1, 1)
    assert out["spatial_true_share"] == pytest.approx(200 / 3)          # 2 of the 3 checkable are true
    assert out["description_fits_lookalike"] == 100.0
    preds["1.png#1"] = "move the right red can to the top right box"                   # a true direction too
    preds["1.png#0"] = "move the right blue can to the top right box"                  # wrong colour, wrong side
    out = disambiguation_scores(preds, [scene])
    assert out["description_fits_lookalike"] == 50.0                  # "blue can" fits no red can
    assert out["spatial_true_share"] == pytest.approx(100 / 3)         # "right" picks can 1, not can 0


def test_without_metadata_or_look_alikes_nothing_is_guessed(scene):
    plain = Scene("2.png", [SceneObject(BBox(0, 0, 10, 10), "tl", ["move the red can to the top left box"])])
    out = disambiguation_scores({"2.png#0": "move the red can to the top left box"}, [plain])
    assert out["spatial_share_lookalike"] is None and out["disambiguation_status"].startswith("n/a")
    out = disambiguation_scores({"1.png#3": "move the green cup to the top right box"}, [scene])
    assert out["spatial_share_lookalike"] is None and out["spatial_share_other"] == 0.0
    assert out["spatial_ratio"] is None and out["disambiguation_status"] == "n/a: no look-alike targets"
    with pytest.raises(KeyError, match="9.png#0"):
        disambiguation_scores({"9.png#0": "x"}, [scene])


def test_the_spatial_references_of_look_alike_targets(scene):
    scene.objects[0].instructions[:] = ["move the left red can to the top right box",
                                        "move the red can to the top right box"]
    scene.objects[1].instructions[:] = ["move the red can next to the yellow bottle to the top right box"]
    scene.objects[2].instructions[:] = ["move the yellow bottle next to the red can to the top right box"]
    got = [(i, text) for _, i, text in spatial_lookalike_references([scene])]
    assert got == [(0, "move the left red can to the top right box"),
                   (1, "move the red can next to the yellow bottle to the top right box")]   # not 2: unique
    from crt_core.experiments.listener_runs import spatial_lookalike_examples

    ex = spatial_lookalike_examples([scene])
    assert [(e.target, e.dest) for e in ex] == [(0, "tr"), (1, "tr")]


def test_the_table_shows_each_condition_and_says_when_a_run_predates_the_check():
    import pandas as pd

    from crt_core.report.tables.table_disambiguation import PREDATES, table_disambiguation

    df = pd.DataFrame([
        {"method": "crt", "condition": "g", "seed": s, "unique_id_share": u, "unique_id_reference_share": 71.0,
         "spatial_share_lookalike": sl, "spatial_share_other": 1.0, "spatial_true_share": 80.0,
         "description_fits_lookalike": 50.0, "probe_lookalike": p, "run_diagnostics_status": "ok"}
         for s, u, sl, p in ((0, 30.0, 40.0, 50.0), (1, 40.0, 50.0, 60.0))]
        + [{"method": "sat", "condition": "g", "seed": 0, "unique_id_share": 0.0,
            "run_diagnostics_status": "n/a: method 'sat'"},
           {"method": "crt", "condition": "f", "seed": 0, "unique_id_share": 5.0}])
    frame = table_disambiguation(df, {}).frame()
    crt = frame[(frame["method"] == "CRT") & (frame["condition"] == "(g)")].iloc[0]
    assert crt["unique id. (look-alikes)"] == "35.0 ± 7.1" and crt["spatial (look-alikes)"] == "45.0 ± 7.1"
    assert crt["seeds"] == "2" and crt["look-alike probe"] == "55.0 ± 7.1"
    sat = frame[frame["method"] == "SAT"].iloc[0]
    assert sat["spatial (look-alikes)"] == PREDATES and sat["unique id. (look-alikes)"] == "0.0 (n=1)"
    assert sat["look-alike probe"] == "n/a"                       # checked, and not a CRT run
    old = frame[(frame["method"] == "CRT") & (frame["condition"] == "(f)")].iloc[0]
    assert old["look-alike probe"] == PREDATES                    # evaluated before the model diagnostics existed
    assert frame.iloc[-1]["method"] == "test references" and frame.iloc[-1]["unique id. (look-alikes)"] == "71.0"


def test_a_fresh_run_without_spatial_expressions_reads_n_a_not_predates(tmp_path):
    """Through the results store, as the tables read it: a run that records its checks (the ``*_status`` strings
    survive load_results) and wrote no spatial expression has spatial true and the model columns n/a."""
    import json

    from crt_core.experiments.results import load_results
    from crt_core.report.tables.table_disambiguation import NOT_APPLICABLE, table_disambiguation

    run = tmp_path / "p_sat_g_s0"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"profile": "p", "method": "sat", "condition": "g", "seed": 0}))
    (run / "metrics.json").write_text(json.dumps({
        "unique_id_share": 0.0, "spatial_share_lookalike": 0.0, "spatial_share_other": 0.0, "spatial_true_share": None,
        "description_fits_lookalike": 10.0, "disambiguation_status": "ok: 97 look-alike and 384 other targets",
        "run_diagnostics_status": "n/a: the model diagnostics run for CRT (g) and its variants"}))
    df = load_results(tmp_path, "p")
    assert df.loc[0, "run_diagnostics_status"].startswith("n/a") and df.loc[0, "disambiguation_status"].startswith("ok")
    sat = table_disambiguation(df, {}).frame().iloc[0]
    assert sat["spatial true"] == NOT_APPLICABLE and sat["look-alike probe"] == NOT_APPLICABLE
    assert sat["spatial (look-alikes)"] == "0.0 (n=1)"


@pytest.mark.parametrize("sentence, flipped", [
    ("move the left red can to the top right box", "move the right red can to the top right box"),
    ("Move the red can on the left to the upper left box.", "move the red can on the right to the upper left box"),
    ("move the red can next to the yellow bottle to the top right box", None),
    ("move the red can to the top right box", None),
])
def test_only_the_target_phrases_direction_is_flipped(sentence, flipped):
    from crt_core.evaluation.identification import flip_target_direction

    assert flip_target_direction(sentence) == flipped


def test_direction_preference_counts_pairs_and_reads_the_model(scene, monkeypatch):
    """A fake model whose log-probability is higher for sentences with 'left': it prefers the true direction
    of a 'left' reference and not of a 'right' one."""
    from types import SimpleNamespace

    import torch

    from crt_core.data.vocab import Vocabulary
    from crt_core.experiments import direction_preference as dp

    scene.objects[0].instructions[:] = ["move the left red can to the top right box"]
    scene.objects[1].instructions[:] = ["move the right red can to the top right box"]
    pairs = dp.direction_pairs([scene])
    assert [(s.object_index, f) for s, _, f in pairs] == [(0, "move the right red can to the top right box"),
                                                           (1, "move the left red can to the top right box")]
    vocab = Vocabulary.build(["move the left right red can to the top box"])
    left = vocab.stoi["left"]

    def fake_logprob(model, batch, tokens):
        return (tokens == left).any(dim=1).float()

    store = SimpleNamespace(batch=lambda samples: None)
    model = torch.nn.Linear(1, 1)
    monkeypatch.setattr(dp, "sequence_logprob", fake_logprob)
    out = dp.direction_preference(model, SimpleNamespace(store=store, vocab=vocab), [scene])
    assert out["pairs"] == 2 and out["prefers_true"] == 50.0 and out["mean_logprob_gap"] == 0.0


def test_variant_best_under_f_has_its_own_row_beside_its_g_row_and_the_note_says_what_f_is():
    import pandas as pd

    from crt_core.report.tables.table_disambiguation import table_disambiguation

    runs = [("crt", "g", 30.0), ("crt", "f", 5.0), ("crt-best", "g", 40.0), ("crt-best", "f", 20.0),
            ("crt-best", "f", 22.0), ("crt-signed", "g", 31.0), ("crt+scst", "g", 29.0), ("sat", "g", 0.0)]
    df = pd.DataFrame([{"method": m, "condition": c, "seed": k, "unique_id_share": u}
                       for k, (m, c, u) in enumerate(runs)])
    table = table_disambiguation(df, {})
    order = [(r[0].text, r[1].text) for r in table.rows]
    best_f, best_g = order.index(("[ours] CRT + " + _best_description(), "(f)")), order.index(
        ("[ours] CRT + " + _best_description(), "(g)"))
    assert best_g == best_f + 1 and order[0][0] == "SAT" and order[-1][0] == "test references"
    assert order.index(("[ours] CRT + signed geometry", "(g)")) < best_f      # the variants in their own order
    assert table.frame().iloc[best_f]["unique id. (look-alikes)"] == "21.0 ± 1.4"
    assert any("(f) is the full model without the context stream X_cont" in n and "a variant's (f) row" in n
               for n in table.notes)


def _best_description() -> str:
    from crt_core.experiments.variants import VARIANTS

    return VARIANTS["best"].description

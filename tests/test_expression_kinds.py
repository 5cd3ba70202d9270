"""Per kind of spatial expression (source bin, position, neighbour): how often it is written, for look-alike
targets and the others, and how often it is true, for hand-made predictions and for the references."""
from __future__ import annotations

import pandas as pd
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.errors import UnknownKey
from crt_core.evaluation.diagnostics import output_diagnostics
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.evaluation.expression_kinds import KIND_KEYS, expression_kind_scores, kind_key
from crt_core.evaluation.fluency import reference_fluency_scores
from crt_core.report.tables.table_disambiguation import (NOT_APPLICABLE, PREDATES, table_disambiguation,
                                                         table_expression_kinds)


def _obj(x: float, y: float, category: str, colours: list[str], bin_code: str, ambiguous: bool,
         refs: list[str]) -> SceneObject:
    meta = {"category": category, "colours": colours, "bin": bin_code, "ambiguous": ambiguous}
    return SceneObject(BBox(x, y, 40, 40), "tr", refs, extra={"synthetic": meta})


@pytest.fixture()
def scene() -> Scene:
    # 0, 1: two red cans side by side in the bottom left bin (look-alikes); 2: a yellow bottle right of can 1;
    # 3: a green cup alone in the top left bin
    return Scene("1.png", [
        _obj(100, 400, "can", ["red"], "bl", True, ["move the left red can to the top right box",       # true
                                                     "move the red can to the top right box"]),
        _obj(200, 400, "can", ["red"], "bl", True, ["move the left red can to the top right box"]),    # false
        _obj(250, 400, "bottle", ["yellow"], "bl", False,
             ["move the yellow bottle in the bottom left box to the top right box"]),                 # true bin
        _obj(100, 100, "cup", ["green"], "tl", False, ["move the green cup to the top right box"])])


def test_each_kind_is_counted_written_and_true_per_group(scene):
    preds = {"1.png#0": "move the left red can in the bottom left box to the top right box",   # bin + position
             "1.png#1": "move the red can next to the yellow bottle to the top right box",      # true neighbour
             "1.png#2": "move the yellow bottle in the top left box to the top right box",      # false bin
             "1.png#3": "move the green cup next to the blue sandal to the top right box"}      # no such neighbour
    out = expression_kind_scores(preds, [scene])
    assert out[kind_key("source bin", "written_lookalike")] == 50.0
    assert out[kind_key("source bin", "written_other")] == 50.0
    assert out[kind_key("source bin", "true")] == 50.0              # can 0's bin holds, the bottle's does not
    assert out[kind_key("position", "written_lookalike")] == 50.0
    assert out[kind_key("position", "written_other")] == 0.0
    assert out[kind_key("position", "true")] == 100.0               # "left" picks can 0 out of the two cans
    assert out[kind_key("neighbour", "written_lookalike")] == 50.0
    assert out[kind_key("neighbour", "written_other")] == 50.0
    assert out[kind_key("neighbour", "true")] == 50.0               # the bottle is there, the sandal is not
    assert out["expression_kinds_status"] == "ok: 2 look-alike and 2 other targets, 3 and 2 references"
    # the look-alike shares agree with disambiguation_scores' counts
    counts = disambiguation_scores(preds, [scene])
    for kind in ("source bin", "position", "neighbour"):
        assert out[kind_key(kind, "written_lookalike")] * 2 / 100 == counts[f"spatial_kind_{kind.replace(' ', '_')}"]


def test_the_references_of_the_same_objects_are_scored_alike(scene):
    out = expression_kind_scores({"1.png#1": "move the red can to the top right box",
                                  "1.png#2": "move the yellow bottle to the top right box"}, [scene])
    assert out[kind_key("position", "written_lookalike", references=True)] == 100.0   # can 1's one reference
    assert out[kind_key("position", "true", references=True)] == 0.0                  # "left" is not can 1
    assert out[kind_key("source bin", "written_other", references=True)] == 100.0
    assert out[kind_key("source bin", "true", references=True)] == 100.0
    assert out[kind_key("neighbour", "written_lookalike", references=True)] == 0.0
    assert out[kind_key("neighbour", "true", references=True)] is None                # none to check
    assert out[kind_key("position", "written_lookalike")] == 0.0 and out[kind_key("position", "true")] is None
    everything = expression_kind_scores({f"1.png#{i}": "move it" for i in range(4)}, [scene])
    assert everything[kind_key("position", "written_lookalike", references=True)] == pytest.approx(200 / 3)
    assert everything[kind_key("position", "true", references=True)] == 50.0


def test_without_metadata_nothing_is_guessed(scene):
    plain = Scene("2.png", [SceneObject(BBox(0, 0, 10, 10), "tl", ["move the red can to the top left box"])])
    out = expression_kind_scores({"2.png#0": "move the left red can to the top left box"}, [plain])
    assert all(out[k] is None for k in KIND_KEYS) and out["expression_kinds_status"].startswith("n/a")
    only_others = expression_kind_scores({"1.png#3": "move the green cup to the top right box"}, [scene])
    assert only_others[kind_key("position", "written_lookalike")] is None
    assert only_others[kind_key("position", "written_other")] == 0.0
    with pytest.raises(UnknownKey, match="9.png#0"):
        expression_kind_scores({"9.png#0": "x"}, [scene])


def _run(scene: Scene, seed: int, preds: dict[str, str], method: str = "crt") -> dict:
    """One run's metrics.json row as load_results gives it, from hand-made predictions."""
    return {"method": method, "condition": "g", "seed": seed, **disambiguation_scores(preds, [scene]),
            **expression_kind_scores(preds, [scene]), **reference_fluency_scores(preds, [scene]),
            **output_diagnostics(preds)}


def test_the_tables_show_each_kind_and_the_repeated_colours_from_hand_made_predictions(scene):
    scene.objects[3].instructions[:] = ["move the green green cup to the top right box"]      # one reference of 5
    plain = {"1.png#0": "move the red can to the top right box", "1.png#1": "move the red can to the top right box",
             "1.png#2": "move the yellow bottle to the top right box", "1.png#3": "move the green cup to the top right box"}
    seed0 = dict(plain, **{"1.png#0": "move the left red can to the top right box",                # true position
                           "1.png#3": "move the green and green cup to the top right box"})    # a repeated colour
    seed1 = dict(plain, **{"1.png#0": "move the left red can to the top right box",
                           "1.png#1": "move the left red can to the top right box"})           # false position
    old = {"method": "sat", "condition": "g", "seed": 0, "unique_id_share": 0.0}               # predates both checks
    df = pd.DataFrame([_run(scene, 0, seed0), _run(scene, 1, seed1), old])

    kinds = table_expression_kinds(df, {}).frame()
    crt = kinds[kinds["method"] == "CRT"].iloc[0]
    assert crt["seeds"] == "2"
    assert crt["position: written (look-alikes)"] == "75.0 ± 35.4"          # 50 and 100
    assert crt["position: written (others)"] == "0.0 ± 0.0"
    assert crt["position: true"] == "75.0 ± 35.4"                           # 100 (1 of 1) and 50 (1 of 2)
    assert crt["neighbour: true"] == NOT_APPLICABLE                         # checked, none written
    assert kinds[kinds["method"] == "SAT"].iloc[0]["position: true"] == PREDATES
    refs = kinds.iloc[-1]
    assert refs["method"] == "test references"
    assert refs["position: written (look-alikes)"] == "66.7" and refs["position: true"] == "50.0"
    assert refs["source bin: written (others)"] == "50.0" and refs["source bin: true"] == "100.0"
    assert refs["neighbour: written (look-alikes)"] == "0.0" and refs["neighbour: true"] == NOT_APPLICABLE

    dis = table_disambiguation(df, {}).frame()
    crt = dis[dis["method"] == "CRT"].iloc[0]
    assert crt["colour repeated (all)"] == "12.5 ± 17.7"                    # 25 and 0
    assert dis[dis["method"] == "SAT"].iloc[0]["colour repeated (all)"] == PREDATES
    assert dis.iloc[-1]["colour repeated (all)"] == "20.0"                  # the references: 1 of 5
    assert crt["spatial (look-alikes)"] == "75.0 ± 35.4"                    # an existing column, as before

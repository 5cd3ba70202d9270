"""Per kind of spatial expression (source bin, position, neighbour): how often it is written, for look-alike
targets and the others, and how often it is true, for hand-made predictions and for the references."""
from __future__ import annotations

import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.errors import UnknownKey
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.evaluation.expression_kinds import KIND_KEYS, expression_kind_scores, kind_key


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

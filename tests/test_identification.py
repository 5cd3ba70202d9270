"""Unique identification: sentences executed against a scene (look-alikes, bins, positions, neighbours)."""
from __future__ import annotations

import collections

import numpy as np
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.identification import (false_spatial_expressions, identification_scores, identifies_target,
                                                object_descriptions, resolve_referent, spatial_expression_kinds,
                                                spatial_expression_verdicts)


def _obj(x: float, y: float, category: str, colours: list[str], bin_code: str, **attrs) -> SceneObject:
    meta = {"category": category, "colours": colours, "bin": bin_code, "ambiguous": True, **attrs}
    return SceneObject(BBox(x, y, 40, 40), "tr", [f"move the {colours[0]} {category} to the top right box"],
                       extra={"synthetic": meta})


@pytest.fixture()
def scene() -> Scene:
    # two red cans side by side in the bottom left bin, a yellow bottle next to the right one, a red can in tl
    return Scene("1.png", [_obj(100, 400, "can", ["red"], "bl"), _obj(200, 400, "can", ["red"], "bl"),
                           _obj(250, 400, "bottle", ["yellow"], "bl"), _obj(100, 100, "can", ["red"], "tl")])


@pytest.mark.parametrize("sentence, referents", [
    ("move the red can to the top right box", [0, 1, 3]),                       # plain description: three fit
    ("move the red can in the bottom left box to the top right box", [0, 1]),   # the source bin narrows it
    ("move the left red can in the bottom left box to the top right box", [0]),
    ("move the red can on the right in the lower left box to the top right box", [1]),
    ("move the red can next to the yellow bottle to the top right box", [1]),
    ("there are two red cans in the bottom left box, move the one on the left to the top right box", [0]),
    ("move the yellow bottle to the top right box", [2]),                       # no look-alike: unique anyway
    ("move the blue can to the top right box", []),                             # fits nothing
    ("move the thing to the top right box", []),                                # no description at all
])
def test_sentences_are_executed_against_the_scene(scene, sentence, referents):
    metas = [o.extra["synthetic"] for o in scene.objects]
    assert resolve_referent(sentence, metas, [o.bbox for o in scene.objects]) == referents


def test_scores_count_look_alike_targets_only_and_report_the_references(scene):
    preds = {"1.png#0": "move the left red can in the bottom left box to the top right box",
             "1.png#1": "move the red can to the top right box"}
    out = identification_scores(preds, [scene])
    assert out["unique_id_targets"] == 2 and out["unique_id_share"] == 50.0
    assert out["unique_id_reference_share"] == 0.0          # "move the red can ..." picks out nobody alone
    with pytest.raises(KeyError, match="9.png#0"):
        identification_scores({"9.png#0": "x"}, [scene])


def test_no_metadata_gives_none_never_a_guess():
    plain = Scene("1.png", [SceneObject(BBox(0, 0, 10, 10), "tl", ["move the red can to the top left box"])])
    assert identifies_target("move the red can to the top left box", plain, 0) is None
    assert identification_scores({"1.png#0": "move it"}, [plain])["unique_id_share"] is None


def test_agrees_with_the_generators_record_of_unique_references():
    """The generator records, per reference, whether its words single the target out; the checker reads the
    sentences alone. They agree on most references of look-alike targets (the generator ignores a source bin
    that it did not mean as a disambiguation, so some disagreement is the record's, not the checker's)."""
    from crt_core.data.synth import make_scene
    from crt_core.data.synth_scene import default_bin_layout

    layout = default_bin_layout(640, 504)
    agree = collections.Counter()
    for k in range(1, 9):
        scene, _ = make_scene(np.random.default_rng(np.random.SeedSequence([0, k])), layout, k)
        for i, obj in enumerate(scene.objects):
            meta = obj.extra["synthetic"]
            if not meta["ambiguous"]:
                continue
            for text, im in zip(obj.instructions, meta["instructions"]):
                if "typo" not in im["noise"]:
                    agree[identifies_target(text, scene, i) == im["unique"]] += 1
    assert sum(agree.values()) > 80
    assert agree[True] / sum(agree.values()) >= 0.8


def test_reranking_gain_is_measured_on_look_alike_targets_with_a_paired_interval(scene):
    from crt_core.experiments.rerank_study import unique_identification_gain

    plain = {f"1.png#{i}": "move the red can to the top right box" for i in range(4)}
    reranked = dict(plain, **{"1.png#0": "move the left red can in the bottom left box to the top right box"})
    out = unique_identification_gain(reranked, plain, [scene])
    assert out["targets"] == 4 and out["plain_share"] == 0.0 and out["reranked_share"] == 25.0
    assert out["diff"] == 25.0 and out["n_images"] == 1     # one image: the interval cannot be wider


@pytest.mark.parametrize("sentence, target, verdicts", [
    ("move the red can to the top right box", 0, {}),                                        # no spatial expression
    ("move the red can in the bottom left box to the top right box", 0, {"source bin": True}),
    ("move the red can in the top left box to the top right box", 0, {"source bin": False}),
    ("move the right red can in the bottom left box to the top right box", 1, {"source bin": True, "position": True}),
    ("move the right red can to the top right box", 0, {"position": False}),                   # can 1 is farther right
    ("move the red can next to the yellow bottle to the top right box", 1, {"neighbour": True}),
    ("move the red can next to the yellow bottle to the top right box", 0, {"neighbour": False}),   # can 1 is nearer
    ("move the red can next to the blue sandal to the top right box", 1, {"neighbour": False}),     # no such object
    ("move the yellow bottle to the top right box", 2, {}),
])
def test_each_kind_of_spatial_expression_is_judged_true_or_false_for_the_target(scene, sentence, target, verdicts):
    """One verdict per kind written (True: it holds for the target), the kinds of spatial_expression_kinds, and
    false_spatial_expressions lists exactly the false ones' reasons, in rule order."""
    metas, boxes = [o.extra["synthetic"] for o in scene.objects], [o.bbox for o in scene.objects]
    got = spatial_expression_verdicts(sentence, metas, boxes, target)
    assert {k: reason is None for k, reason in got.items()} == verdicts
    assert list(got) == spatial_expression_kinds(sentence, metas)
    assert false_spatial_expressions(sentence, metas, boxes, target) == [r for r in got.values() if r]


def test_object_descriptions_reads_the_target_then_each_neighbour():
    assert object_descriptions("move the white cup next to the white jar to the top right box") == [
        ("cup", ["white"], 2, 4), ("jar", ["white"], 7, 9)]
    assert object_descriptions("move the silver and silver scissors to the top right box") == [
        ("scissors", ["silver", "silver"], 2, 6)]
    assert object_descriptions("move it to the top right box") == []

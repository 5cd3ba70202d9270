"""Target checks against the synthetic generator's metadata."""
import numpy as np
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.target_check import check_target, target_check_scores

RED_CAN = {"category": "can", "colours": ["red"]}


@pytest.mark.parametrize("sentence, meta, category, colours, ok", [
    ("move the red can next to the yellow bottle to the top left box", RED_CAN, "can", ["red"], (True, True)),
    ("there are two red cans in the bottom right box, move the one on the left to the top left bin", RED_CAN,
     "can", ["red"], (True, True)),
    ("Put the blue and white tissue box in the upper-left box.", {"category": "tissue box",
                                                                 "colours": ["blue", "white"]},
     "tissue box", ["blue", "white"], (True, True)),
    ("Put the blue and white tissue box in the upper-left box.", {"category": "box", "colours": ["blue"]},
     "tissue box", ["blue", "white"], (False, False)),
    ("pick up the package in the top right box and put it in the lower left container",
     {"category": "box", "colours": ["green"]}, "box", [], (True, True)),
    ("move the gray bottle to the top right box", {"category": "bottle", "colours": ["grey"]}, "bottle",
     ["grey"], (True, True)),
    ("move the red tin to the top right box", {"category": "can", "colours": ["blue"]}, "can", ["red"],
     (True, False)),
    ("move the leftmost red colored can to the top right box", RED_CAN, "can", ["red"], (True, True)),
    ("move it to the top right box", RED_CAN, None, [], (False, False)),
    ("move the box at the top left to the bottom right", {"category": "cup", "colours": ["red"]}, None, [],
     (False, False)),
])
def test_check_target(sentence, meta, category, colours, ok):
    r = check_target(sentence, meta)
    assert r["category_named"] == category
    assert r["colours_named"] == colours
    assert (r["category_ok"], r["colour_ok"]) == ok
    assert r["both_ok"] == (ok[0] and ok[1])


def test_wrong_colours_are_listed():
    r = check_target("grab the red and yellow mug", {"category": "cup", "colours": ["red", "white"]})
    assert r["wrong_colours"] == ["yellow"] and r["missing_colours"] == ["white"]


def test_no_metadata_gives_none():
    r = check_target("move the red can to the top right box", None)
    assert r["category_ok"] is None and r["colour_ok"] is None and r["category_named"] == "can"


def _scene(metas):
    objs = [SceneObject(BBox(0, 0, 10, 10), "tr", ["x"], extra={"synthetic": m} if m else {}) for m in metas]
    return Scene("1.png", objs)


def test_scores():
    scene = _scene([RED_CAN, {"category": "ball", "colours": ["blue"]}, {"category": "cup", "colours": ["pink"]}])
    preds = {"1.png#0": "move the red can to the top right box", "1.png#1": "move the red ball to the top box",
             "1.png#2": "move the pink bottle to the top right box"}
    s = target_check_scores(preds, [scene])
    assert s["target_category_accuracy"] == pytest.approx(200 / 3)
    assert s["target_colour_accuracy"] == pytest.approx(200 / 3)
    assert s["target_both_accuracy"] == pytest.approx(100 / 3)
    assert s["target_checked"] == 3
    with pytest.raises(KeyError, match="9.png#0"):
        target_check_scores({"9.png#0": "x"}, [scene])


def test_scores_without_metadata_are_none():
    s = target_check_scores({"1.png#0": "move the red can"}, [_scene([None])])
    assert s["target_category_accuracy"] is None and s["target_checked"] == 0
    assert s["target_check_status"].startswith("n/a")


def test_generator_references_pass():
    """Reference instructions written by the generator name their target correctly (except noise)."""
    from crt_core.data.synth import make_scene
    from crt_core.data.synth_scene import default_bin_layout

    layout = default_bin_layout(320, 252)
    checked = failed = 0
    for k in (1, 2):
        scene, _ = make_scene(np.random.default_rng(np.random.SeedSequence([0, k])), layout, k)
        for obj in scene.objects:
            meta = obj.extra["synthetic"]
            for text, im in zip(obj.instructions, meta["instructions"]):
                if im["colour"] in ("wrong", "seen_white") or "typo" in im["noise"]:   # recorded deviations
                    continue
                checked += 1
                failed += not check_target(text, meta)["both_ok"]
    assert checked > 50 and failed == 0


def _find_target_noun_reference(tokens):
    """The slow reference of find_target_noun: every category phrase tried at every position, in
    CATEGORY_PHRASES' order (the fast path tries only the phrases that start with the token there)."""
    from crt_core.evaluation import target_check as tc
    for start in range(len(tokens)):
        for phrase, category in tc.CATEGORY_PHRASES:
            end = start + len(phrase)
            if tuple(tokens[start:end]) == phrase and not tc._is_bin_noun(tokens, start, end) \
                    and not tc._is_verb(tokens, start, end):
                return start, end, category
        if tokens[start] in tc.GENERIC_NOUNS and start > 0:
            before = tokens[start - 1]
            generic = (before in tc.COLOUR_SYNONYMS if tokens[start] == "one" else
                       before in tc.COLOUR_SYNONYMS or before in tc.NOUN_PHRASE_FILLERS or before in ("the", "a", "an"))
            if generic:
                return start, start + 1, None
    return None


def test_find_target_noun_equals_its_slow_reference_on_a_whole_corpus(smoke_dataset):
    from crt_core.data.loading import load_scenes
    from crt_core.evaluation.target_check import find_target_noun, tokens_of
    sentences = [t for s in load_scenes(smoke_dataset, "train") for o in s.objects for t in o.instructions]
    sentences += ["can you move the can to the box", "the small orange one on the left", "put the thing in the bin",
                  "move the box to the upper right box", "", "move the pair of flip flops to the top box"]
    assert len(sentences) > 200
    for sentence in sentences:
        tokens = tokens_of(sentence)
        assert find_target_noun(tokens) == _find_target_noun_reference(tokens), sentence

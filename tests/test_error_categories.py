"""The paper's error categories on a hand-built scene: one case per category, and the one-main-cause priority."""
from __future__ import annotations

import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.error_categories import PRIORITY, classify_output, form_faults, target_errors


def _obj(x: float, y: float, category: str, colours: list[str], bin_code: str, **attrs) -> SceneObject:
    meta = {"category": category, "colours": colours, "bin": bin_code, **attrs}
    return SceneObject(BBox(x, y, 40, 40), "tr", [f"move the {colours[0]} {category} to the top right box"],
                       extra={"synthetic": meta})


# two red cans side by side in the bottom left bin, a yellow bottle next to the right one; a blue and white
# striped sandal and white gloves in the top right bin; a black marker in the bottom right bin. Every target
# goes to the top right box.
SCENE = Scene("1.png", [_obj(100, 400, "can", ["red"], "bl"), _obj(200, 400, "can", ["red"], "bl"),
                        _obj(250, 400, "bottle", ["yellow"], "bl"),
                        _obj(500, 100, "sandal", ["blue", "white"], "tr", pattern="striped"),
                        _obj(600, 100, "glove", ["white"], "tr"), _obj(500, 400, "marker", ["black"], "br")])
LEFT_CAN = "move the left red can in the bottom left box to the top right box"


@pytest.mark.parametrize("target, sentence, cause", [
    (0, LEFT_CAN, "correct"),
    (5, "move the black marker to the top right box", "correct"),
    # the paper's examples: "white gloves" -> "white and green box" (STE), sandals -> "tube" (MTE)
    (4, "move the white and green box to the top right box", "STE"),
    (4, "move it to the top right box", "STE"),                                  # no target described
    (3, "move the blue and white tube to the top right box", "MTE"),              # sandal and tube: both long
    (5, "move the round black thing to the top right box", "MTE"),                # a marker is long and thin
    (3, "move the blue and yellow sandal to the top right box", "MTE"),           # one colour right, one wrong
    (0, LEFT_CAN.replace("top right", "bottom right"), "DE"),
    (0, "move the left red can in the bottom left box", "DE"),                     # names no destination
    (0, LEFT_CAN.replace("left red", "right red"), "SE"),                          # the other can is the right one
    (0, "move the red can next to the yellow bottle to the top right box", "SE"),  # the bottle is by can 1
    (5, "move the black marker next to the blue ball to the top right box", "SE"),  # no blue ball anywhere
    (5, "move the black marker from the top left box to the top right box", "SE"),  # it is in the bottom right
    (3, "move the white and white sandal to the top right box", "O"),              # "X and X"
    (5, "move the black marker to the top right box and", "O"),                    # broken: ends on "and"
    (5, "", "O"),                                                                  # empty
])
def test_one_case_per_category(target, sentence, cause):
    verdict = classify_output(sentence, SCENE, target)
    assert verdict["cause"] == cause, verdict
    assert sum(verdict["labels"].values()) == (cause != "correct")
    assert set(verdict["labels"]) == {"STE", "MTE", "DE", "SE", "O"}


@pytest.mark.parametrize("target, sentence, found", [
    (4, "move the white and green box to the bottom left box", ["STE", "DE"]),
    (0, LEFT_CAN.replace("left red", "right red").replace("top right", "bottom right"), ["DE", "SE"]),
    (0, LEFT_CAN.replace("left red can", "right red and white can"), ["SE", "MTE"]),
    (3, "move the blue and blue tube to the top right box", ["MTE", "O"]),
])
def test_the_main_cause_is_the_first_finding_in_priority_order(target, sentence, found):
    assert PRIORITY == ("STE", "DE", "SE", "MTE", "O")
    verdict = classify_output(sentence, SCENE, target)
    assert verdict["found"] == found and verdict["cause"] == found[0]
    assert verdict["labels"][found[0]] == 1 and verdict["labels"][found[1]] == 0     # secondary: in reasons only
    assert verdict["reasons"].count(":") >= 2


def test_severity_rules():
    meta = {"category": "ball", "colours": ["pink"]}
    assert target_errors("move the orange and black ball to the top left box", meta)[0] == "serious"
    assert target_errors("move the pink cup to the top left box", meta)[0] == "minor"        # both round
    assert target_errors("move the pink marker to the top left box", meta)[0] == "serious"   # another shape
    two = {"category": "sandal", "colours": ["blue", "white"]}
    assert target_errors("move the blue and red tube to the top left box", two)[0] == "serious"  # two minor
    assert target_errors("move the blue sandal to the top left box", two) == (None, [])


def test_form_faults():
    assert form_faults("move the white and white bottle to the top left box") == ["repetition: 'white and white'"]
    assert form_faults("move the the can to the box") == ["repetition: 'the' twice in a row"]
    assert form_faults("move the can to the box to the box") == ["repetition: 'to the box' twice in a row"]
    assert form_faults("put the red can in the top left box") == []
    assert form_faults("put the to box") == ["broken grammar: 'the to'"]
    assert form_faults("  ") == ["empty output"]


def test_without_metadata_only_destination_and_others_are_decided():
    plain = Scene("2.png", [SceneObject(BBox(0, 0, 10, 10), "tl", ["move the red can to the top left box"])])
    verdict = classify_output("move the blue cup to the top right box", plain, 0)
    assert verdict["labels"] == {"DE": 1, "O": 0} and verdict["cause"] == "DE"
    assert classify_output("move the red can to the top left box", plain, 0)["cause"] == "correct"


def test_agrees_with_the_generators_record_of_its_references():
    """The generator records, per reference, whether it wrote a wrong colour on purpose and which noise it added;
    the rules read the sentences alone. Wrong colours are found; clean references are seldom flagged (a few
    generator phrasings, e.g. "the bottom right, the bottom right corner", are flagged as O; see the report)."""
    import collections

    import numpy as np

    from crt_core.data.synth import make_scene
    from crt_core.data.synth_scene import default_bin_layout

    layout = default_bin_layout(640, 504)
    wrong, clean, spatial = collections.Counter(), collections.Counter(), collections.Counter()
    for k in range(1, 11):
        scene, _ = make_scene(np.random.default_rng(np.random.SeedSequence([0, k])), layout, k)
        for i, obj in enumerate(scene.objects):
            for text, im in zip(obj.instructions, obj.extra["synthetic"]["instructions"]):
                found = set(classify_output(text, scene, i)["found"])
                if im["colour"] == "wrong":
                    wrong[bool(found & {"STE", "MTE"})] += 1
                if not im["noise"]:
                    clean[bool(found)] += 1
                    if im["spatial"]:
                        spatial["SE" in found] += 1
    assert sum(wrong.values()) >= 8 and wrong[True] / sum(wrong.values()) >= 0.8
    assert sum(clean.values()) > 400 and clean[True] / sum(clean.values()) <= 0.05
    assert sum(spatial.values()) > 100 and spatial[True] / sum(spatial.values()) <= 0.08

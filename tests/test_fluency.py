"""Fluency: a colour word repeated within one object description, found by the project's own reading of
descriptions; a colour shared by the target and a neighbour is not a repeat."""
from __future__ import annotations

import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.errors import UnknownKey
from crt_core.evaluation.diagnostics import output_diagnostics
from crt_core.evaluation.fluency import (description_colour_words, reference_fluency_scores, repeated_colour_share,
                                         repeated_colours)


@pytest.mark.parametrize("sentence, repeated", [
    ("move the silver and silver scissors to the top right box", ["silver"]),
    ("pick up the yellow and yellow sandal and put it in the top right box", ["yellow"]),
    ("take the pink and pink one to the upper left box", ["pink"]),                 # a generic noun
    ("pick up the white and white and put it in the bottom left box", ["white"]),   # the noun left out
    ("fetch the blue blue spiral notebook and put it in the top left box", ["blue"]),
    ("move the red can next to the white and white jar to the top right box", ["white"]),   # the neighbour's own
])
def test_a_colour_written_twice_in_one_description_is_found(sentence, repeated):
    assert repeated_colours(sentence) == repeated


@pytest.mark.parametrize("sentence", [
    "move the white cup next to the white jar to the top right box",      # two objects of one colour
    "take the blue one and the blue cup to the top left box",
    "move the red and white can to the top left box",
    "move the metallic silver spoon to the top left box",                 # an alias and its colour: two words
    "move the grey and gray can to the top left box",
    "move the can to the top left box",
    "move it to the top left box",
])
def test_no_repeat_where_each_description_names_a_colour_once(sentence):
    assert repeated_colours(sentence) == []


def test_description_colour_words_keep_the_target_and_the_neighbour_apart():
    assert description_colour_words("move the white cup next to the white jar to the top right box") == [
        ["white"], ["white"]]
    assert description_colour_words("move the red can next to the white and white to the top right box") == [
        ["red"], ["white", "white"]]


def test_the_share_is_over_sentences_in_the_run_diagnostics_and_for_the_references():
    sentences = {"1.png#0": "move the silver and silver scissors to the top right box",
                 "1.png#1": "move the white cup next to the white jar to the top right box",
                 "2.png#0": "move the red can to the top left box",
                 "2.png#1": "pick up the white and white and put it in the bottom left box"}
    assert repeated_colour_share(sentences.values()) == 50.0
    assert repeated_colour_share([]) is None
    assert output_diagnostics(sentences)["repeated_colour_share"] == 50.0
    scene = Scene("1.png", [SceneObject(BBox(0, 0, 10, 10), "tr", ["move the red red can to the top right box",
                                                                   "move the red can to the top right box"]),
                            SceneObject(BBox(20, 0, 10, 10), "tr", ["move the blue cup to the top right box"])])
    assert reference_fluency_scores({"1.png#0": "x", "1.png#1": "y"}, [scene]) == {
        "reference_repeated_colour_share": pytest.approx(100 / 3)}
    assert reference_fluency_scores({"1.png#1": "y"}, [scene])["reference_repeated_colour_share"] == 0.0
    with pytest.raises(UnknownKey):
        reference_fluency_scores({"9.png#0": "x"}, [scene])

"""The rule-based destination parser: destinations, not sources; None when no destination is named."""
from __future__ import annotations

import pytest

from crt_core.evaluation.destination import destination_accuracy, find_locations, parse_destination, tokens_of

# (sentence, expected destination). Sources differ from destinations wherever a source is given.
CASES: list[tuple[str, str | None]] = [
    # the brief's examples
    ("move the red can in the top left box to the lower right bin", "br"),
    ("pick up the green sachet and put it in the upper left box", "tl"),
    ("put the bottle that is in the bottom right corner into the top-right container", "tr"),
    ("take the blue cup from the upper left box and place it in the bottom left one", "bl"),
    ("bring the tissue box to the right top corner", "tr"),
    ("grab the white glove and drop it in the box at the top right", "tr"),
    # destination markers
    ("Move the blue and white tissue box to the top right bin.", "tr"),
    ("move the yellow ball into the bottom-left basket", "bl"),
    ("Place the sandal onto the lower left area", "bl"),
    ("push the jar towards the upper right section", "tr"),
    ("put the spray bottle in the left bottom container", "bl"),
    ("put in the top right box the orange snack bag", "tr"),
    ("put the red tube down in the lower left corner", "bl"),
    ("pick up the mug and put it back in the upper right one", "tr"),
    ("set the green can on the right upper box", "tr"),
    ("drop the flip-flop at the bottom right", "br"),
    ("throw the crumpled snack bag into the top left", "tl"),
    ("the black sock belongs in the lower right bin", "br"),
    ("the cotton glove that is in the top left container should be in the bottom right one", "br"),
    ("i want the scissors in the bottom left hand box", "bl"),
    # sources with in / from / at / relative clauses, destination elsewhere
    ("move the can from the top right box to the top left box", "tl"),
    ("take the black bottle out of the lower left bin and put it in the lower right bin", "br"),
    ("grab the ball sitting in the upper left box and move it to the bottom left box", "bl"),
    ("move the jar which is located in the bottom left corner to the top right corner", "tr"),
    ("the cup that's in the lower right box goes to the upper right box", "tr"),
    ("move the tube at the top left to the bottom left", "bl"),
    ("take the box in the upper right container and put it into the lower left container", "bl"),
    ("bring the glove from the box at the bottom right to the box at the top left", "tl"),
    ("move the red can on the left in the bottom right box to the upper left box", "tl"),
    ("put the one in the top left box in the bottom right box", "br"),
    ("pick up the sandal in the bottom left and drop it at the top-left", "tl"),
    ("move the bottle next to the yellow can in the top right box into the lower right one", "br"),
    ("put the can at the top of the upper left box in the lower left box", "bl"),
    ("move the cup to the one in the lower right", "br"),
    ("pick up the gray tin in the up right box and put it to the down left box", "bl"),
    ("carry the upper-left box's red carton over to the lower-right bin", "br"),
    ("pick up right can and put it in the top left box", "tl"),
    # typos and doubled words
    ("Pick up the black pot and put it into the bottom letf box.", "bl"),
    ("move the yellow snack bag to the lowre right box", "br"),
    ("move the green box to te top right corner", "tr"),
    ("Puut the red bag in the bottom-right bin.", "br"),
    ("Bring the black sandal to the lower lower right box", "br"),
    ("Move the red colored can over to the bin at at the bottom right", "br"),
    ("Place the gray glove in the top left container in the lwoer right bin.", "br"),
    # no destination: only a source, one-sided words, nothing at all
    ("move the red can in the top left box", None),
    ("pick up the green sachet in the bottom right corner", None),
    ("grab the bottle from the upper right box", None),
    ("put the can in the left box", None),
    ("move the one on the right to the top box", None),
    ("take the red can next to the yellow bottle", None),
    ("pick up the cup", None),
    ("put the red and black marker in top left corner away", None),
    ("move the pot in the top left box", None),           # "pot" is not a typo of "put"
    ("lift the top light blue can", None),                # "light" is not a typo of "right"
    ("", None),
]


@pytest.mark.parametrize("sentence,expected", CASES)
def test_parse_destination(sentence: str, expected: str | None) -> None:
    assert parse_destination(sentence) == expected, find_locations(sentence)


def test_enough_cases_and_sources_differ() -> None:
    assert len(CASES) >= 30
    with_source = [s for s, d in CASES if d is not None and len(find_locations(s)) >= 2]
    assert len(with_source) >= 10
    for sentence in with_source:
        codes = {loc.code for loc in find_locations(sentence)}
        assert len(codes) >= 2, sentence   # the source really is a different bin


def test_roles_of_source_and_destination() -> None:
    locs = find_locations("move the red can in the top left box to the lower right bin")
    assert [(l.code, l.marker, l.role) for l in locs] == [("tl", "in", "weak"), ("br", "to", "destination")]
    locs = find_locations("put the bottle that is in the bottom right corner into the top-right container")
    assert [(l.code, l.role) for l in locs] == [("br", "source"), ("tr", "destination")]
    locs = find_locations("grab it and drop it in the box at the top right")
    assert [(l.code, l.marker, l.role) for l in locs] == [("tr", "in", "destination")]


def test_typo_repair_is_conservative() -> None:
    assert tokens_of("bottm right") == ["bottom", "right"]
    assert tokens_of("bottm of the box") == ["bottm", "of", "the", "box"]     # no exact partner: unchanged
    assert tokens_of("the light blue one on the right") == ["the", "light", "blue", "one", "on", "the", "right"]
    assert tokens_of("teh tin") == ["the", "tin"]


def test_tokens_split_hyphens_and_punctuation() -> None:
    assert tokens_of("Top-Right, that's it!") == ["top", "right", "that", "s", "it"]
    with pytest.raises(TypeError):
        tokens_of(None)  # type: ignore[arg-type]


def test_destination_accuracy_counts() -> None:
    sentences = {"a": "move the can to the top left box", "b": "put it in the lower right bin",
                 "c": "pick up the can", "d": "move the can to the top right box"}
    gold = {"a": "tl", "b": "br", "c": "bl", "d": "bl"}
    out = destination_accuracy(sentences, gold)
    assert out["n"] == 4
    assert out["accuracy"] == pytest.approx(0.5)
    assert out["coverage"] == pytest.approx(0.75)
    assert out["accuracy_when_parsed"] == pytest.approx(2 / 3)
    assert out["confusion"]["bl"] == {"tl": 0, "tr": 1, "bl": 0, "br": 0, "none": 1}
    assert out["confusion"]["tl"]["tl"] == 1
    assert {e[0] for e in out["errors"]} == {"c", "d"}


def test_destination_accuracy_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="different ids"):
        destination_accuracy({"a": "x"}, {"b": "tl"})
    with pytest.raises(ValueError, match=r"gold\['a'\].*'middle'"):
        destination_accuracy({"a": "x"}, {"a": "middle"})
    with pytest.raises(ValueError, match="no sentences"):
        destination_accuracy({}, {})

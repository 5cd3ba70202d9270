"""Calibration rows: the fast constant CIDEr-D equals pycocoevalcap's, the candidate set is bounded, the
leave-one-out pairs are right, and the rows come out of the real scorer (no features: NN row left out)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from crt_core.config import get_profile
from crt_core.experiments.calibration import ConstantCider, calibrate_dataset, candidate_sentences, leave_one_out
from crt_core.report.tables.calibration_table import calibration_table
from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.data.vocab import tokenize
from crt_core.evaluation.metrics import cider_d

REFS = {"a": ["move the red can to the top left box", "put the red tin in the upper left bin"],
        "b": ["take the blue cup to the bottom right box", "move the blue mug to the lower right box",
              "blue cup to bottom right"],
        "c": ["place the green ball in the top right box"],
        "d": ["grab the yellow sponge and put it in the top left container", "move the sponge to the top left"]}


@pytest.mark.parametrize("sentence", ["move the red can to the top left box", "put it in the box",
                                      "blue", "take the yellow sponge to the upper left bin please"])
def test_constant_cider_matches_pycocoevalcap(sentence: str) -> None:
    fast = ConstantCider(REFS)
    cand = {k: " ".join(tokenize(sentence)) for k in REFS}
    refs = {k: [" ".join(tokenize(r)) for r in v] for k, v in REFS.items()}
    mean, per = cider_d(cand, refs)
    assert fast.score(sentence) == pytest.approx(100 * mean, abs=1e-6)
    assert list(fast.per_object_scores(sentence)) == pytest.approx(per, abs=1e-8)


def _scene() -> Scene:
    box = BBox(1, 1, 5, 5)
    return Scene("1.png", [SceneObject(box, "tl", ["a b c", "a b d", "x"]), SceneObject(box, "br", ["only"])])


def test_leave_one_out_and_candidates() -> None:
    cands, refs = leave_one_out([_scene()])
    assert set(cands) == {"1.png#0~0", "1.png#0~1", "1.png#0~2"}          # single-reference objects left out
    assert refs["1.png#0~1"] == ["a b c", "x"] and cands["1.png#0~1"] == "a b d"
    got = candidate_sentences([_scene()], k=2)
    assert len(got) == 4 and len(set(got)) == 4


def test_calibrate_rows_without_features(smoke_dataset: Path, tmp_path: Path) -> None:
    cal = calibrate_dataset(smoke_dataset, get_profile("smoke"), with_features=False, out_dir=tmp_path)
    saved = json.loads((tmp_path / "smoke.json").read_text())      # what Table II's calibration rows read
    assert saved["rows"] == cal.rows and saved["profile"] == "smoke"
    assert set(cal.rows) == {"constant sentence", "human leave-one-out"}
    assert "no feature store" in cal.details["nearest-neighbour copy"]
    for row in cal.rows.values():
        assert set(row) == {"BLEU4", "ROUGE-L", "METEOR", "CIDEr-D"} and all(0 <= v <= 1000 for v in row.values())
    assert cal.rows["human leave-one-out"]["CIDEr-D"] > cal.rows["constant sentence"]["CIDEr-D"]
    table = calibration_table(cal)
    assert table.loc["paper: ORT (real PFN-PIC)", "BLEU4"] == 8.0
    assert table.loc["paper: CRT (real PFN-PIC)", "ROUGE-L"] == 49.7
    assert cal.to_json()["constant_sentence"] == cal.constant

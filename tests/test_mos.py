"""MOS tooling: the blinded sheet and the analysis, on a hand-written fixture (tests/fixtures/mos)."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.rating_study import rank_biserial
from crt_core.report.human.mos import analyse_mos, mos_sheet, parse_ratings, ratings_collected, write_mos_files

FIXTURE = Path(__file__).parent / "fixtures" / "mos"


def _scenes(n_objects: int = 8) -> list[Scene]:
    objs = [SceneObject(BBox(10.0 * i, 5.0, 20.0, 30.0), "tr", [f"move thing {i} to the top right box",
                                                              f"put thing {i} in the upper right bin"])
            for i in range(n_objects)]
    return [Scene("1.png", objs)]


def test_sheet_is_blinded_shuffled_and_keyed():
    scenes = _scenes()
    refs = {f"1.png#{i}": o.instructions for i, o in enumerate(scenes[0].objects)}
    aben = {k: "aben sentence " + k for k in refs}
    crt = {k: "crt sentence " + k for k in refs}
    sheet, key = mos_sheet(refs, aben, crt, scenes, n=5, seed=3)
    assert len(sheet) == 15 and len(key) == 15
    assert "system" not in sheet.columns and "key" not in sheet.columns
    assert (sheet["rating"] == "").all()
    assert sheet["row_id"].is_unique and list(sheet["row_id"]) == list(key["row_id"])
    assert all(sorted(g) == ["aben", "crt", "reference"] for _, g in key.groupby("item_id")["system"])
    # shuffled: the systems do not come in a fixed repeating order
    assert list(key["system"][:3]) != ["reference", "aben", "crt"] or list(key["system"][3:6]) != \
        ["reference", "aben", "crt"]
    # every sentence is the right system's for its key
    joined = sheet.merge(key, on=["row_id", "item_id"])
    for _, row in joined.iterrows():
        if row["system"] == "reference":
            assert row["sentence"] in refs[row["key"]]
        else:
            assert row["sentence"] == f"{row['system']} sentence {row['key']}"
    again, _ = mos_sheet(refs, aben, crt, scenes, n=5, seed=3)
    pd.testing.assert_frame_equal(sheet, again)
    other, _ = mos_sheet(refs, aben, crt, scenes, n=5, seed=4)
    assert not sheet.equals(other)


def test_sheet_files_round_trip_as_not_collected(tmp_path):
    scenes = _scenes(3)
    refs = {f"1.png#{i}": o.instructions for i, o in enumerate(scenes[0].objects)}
    sheet, key = mos_sheet(refs, refs, {k: v[0] for k, v in refs.items()}, scenes, n=50)
    paths = write_mos_files(sheet, key, tmp_path, "smoke")
    assert paths["sheet"].name == "smoke_sheet.csv" and paths["key"].name == "smoke_key.csv"
    assert not ratings_collected(paths["sheet"])          # an unfilled sheet holds no ratings


def test_analysis_of_the_fixture():
    res = analyse_mos(FIXTURE / "ratings.csv", FIXTURE / "key.csv")
    s = res["systems"]
    assert s["reference"]["mean"] == pytest.approx(25 / 6)
    assert s["aben"]["mean"] == pytest.approx(8 / 6)
    assert s["crt"]["mean"] == pytest.approx(16 / 6)
    assert s["crt"]["std"] == pytest.approx(np.std([3, 3, 2, 4, 1, 3], ddof=1))
    assert s["crt"]["n"] == 6
    assert res["unrated"] == 1 and res["raters"] == 1
    t = res["test"]
    assert t["n_pairs"] == 6 and t["statistic"] == pytest.approx(2.0)     # min(W+ = 19, W- = 2)
    assert t["effect_size"] == pytest.approx(17 / 21)
    assert 0.01 < t["p"] < 0.2
    assert list(res["table"]["system"]) == ["reference", "aben", "crt"]


def test_rank_biserial_signs():
    assert rank_biserial(np.array([1, 2, 3])) == 1.0
    assert rank_biserial(np.array([-1, -2])) == -1.0
    assert np.isnan(rank_biserial(np.array([0, 0])))


def test_bad_rating_names_file_line_and_field(tmp_path):
    bad = tmp_path / "ratings.csv"
    text = (FIXTURE / "ratings.csv").read_text().splitlines()
    text[3] = text[3].replace(",1,alice", ",6,alice")
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match=r"ratings.csv: line 4: field 'rating'"):
        parse_ratings(bad)
    unknown = tmp_path / "ratings2.csv"
    unknown.write_text("row_id,rating\nr9999,3\n")
    with pytest.raises(ValueError, match=r"line 2: field 'row_id'"):
        analyse_mos(unknown, FIXTURE / "key.csv")


def test_key_is_not_replaced_while_ratings_exist(tmp_path):
    scenes = _scenes(3)
    refs = {f"1.png#{i}": o.instructions for i, o in enumerate(scenes[0].objects)}
    sheet, key = mos_sheet(refs, refs, refs, scenes)
    write_mos_files(sheet, key, tmp_path, "p")
    (tmp_path / "p_ratings.csv").write_text("row_id,rating\n")
    with pytest.raises(FileExistsError, match="p_ratings.csv"):
        write_mos_files(sheet, key, tmp_path, "p")
    write_mos_files(sheet, key, tmp_path, "p", overwrite=True)

"""The error-analysis sheet: automatic STE/MTE/DE labels on crafted cases, counts, validation."""
import json

import pandas as pd
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.evaluation.error_analysis import error_counts, error_sheet, read_sheet, write_sheet


def _obj(dest, meta):
    return SceneObject(BBox(0, 0, 10, 10), dest, ["ref one", "ref two"], extra={"synthetic": meta} if meta else {})


SCENES = [
    Scene("1.png", [_obj("tr", {"category": "can", "colours": ["red"]}),
                    _obj("bl", {"category": "box", "colours": ["blue", "white"]}),
                    _obj("tl", {"category": "bottle", "colours": ["green"]}),
                    _obj("br", {"category": "ball", "colours": ["pink"]})]),
    Scene("2.png", [_obj("tr", None)]),
]
PREDS = {
    "1.png#0": "move the red can to the top right box",                 # no error
    "1.png#1": "move the blue and yellow box to the bottom left box",   # one wrong colour: MTE
    "1.png#2": "move the green can to the top right box",               # wrong category and bin: STE, DE
    "1.png#3": "move the orange and black ball to the lower right bin",  # two wrong colours: STE
    "2.png#0": "move the red can to the top left box",                  # no metadata: DE only
}


def test_automatic_labels_on_crafted_cases():
    sheet = error_sheet(PREDS, SCENES, n=100, seed=0).set_index("key")
    assert len(sheet) == 5
    def labels(k):
        return tuple(sheet.loc[k, c] for c in ("STE", "MTE", "DE", "SE", "O"))
    assert labels("1.png#0") == (0, 0, 0, "", "")
    assert labels("1.png#1") == (0, 1, 0, "", "")
    assert labels("1.png#2") == (1, 0, 1, "", "")
    assert labels("1.png#3") == (1, 0, 0, "", "")
    assert labels("2.png#0") == ("", "", 1, "", "")
    assert sheet.loc["1.png#0", "auto_labels"] == "STE,MTE,DE"
    assert sheet.loc["2.png#0", "auto_labels"] == "DE"
    assert sheet.loc["1.png#1", "target"] == "blue and white box"
    assert sheet.loc["2.png#0", "target"] == "n/a (no metadata)"
    assert sheet.loc["1.png#0", "references"] == "ref one || ref two"


def test_sample_is_seeded_and_reads_run_folders(tmp_path):
    with open(tmp_path / "predictions.jsonl", "w") as f:
        for k, v in PREDS.items():
            f.write(json.dumps({"key": k, "prediction": v}) + "\n")
    a = error_sheet(tmp_path, SCENES, n=3, seed=1)
    b = error_sheet(PREDS, SCENES, n=3, seed=1)
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == 3 and set(a["key"]) <= set(PREDS) and list(a["sample"]) == [1, 2, 3]
    with pytest.raises(KeyError):
        error_sheet({"7.png#0": "x"}, SCENES)


def test_counts_say_what_is_automatic(tmp_path):
    sheet = error_sheet(PREDS, SCENES)
    counts = error_counts(sheet).set_index("category")
    assert counts.loc["STE", "count"] == 2 and counts.loc["STE", "ours"] == "2 (4 of 5 annotated)"
    assert counts.loc["MTE", "count"] == 1 and counts.loc["DE", "count"] == 2
    assert counts.loc["DE", "labelled by"] == "automatic" and counts.loc["DE", "ours"] == "2"
    assert counts.loc["SE", "labelled by"] == "not annotated" and pd.isna(counts.loc["SE", "count"])
    assert counts.loc["total", "count"] == 5                         # 2 STE + 1 MTE + 2 DE
    assert counts.loc["total", "ours"].startswith("5 (4 / 5)")       # 4 samples have at least one error
    # a human fills SE for every row; one syntax error
    path = write_sheet(sheet, tmp_path / "sheet.csv")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited["SE"] = ["1", "0", "0", "0", "0"]
    edited.to_csv(path, index=False)
    counts = error_counts(read_sheet(path)).set_index("category")
    assert counts.loc["SE", "count"] == 1 and counts.loc["SE", "labelled by"] == "human"


def test_bad_label_names_file_line_and_field(tmp_path):
    path = write_sheet(error_sheet(PREDS, SCENES), tmp_path / "sheet.csv")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited.loc[1, "SE"] = "yes"
    edited.to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"sheet.csv: line 3: field 'SE'"):
        read_sheet(path)


def test_save_sheet_never_overwrites_human_labels(tmp_path):
    from crt_core.evaluation.error_analysis import save_sheet

    sheet = error_sheet(PREDS, SCENES)
    path, status = save_sheet(sheet, tmp_path / "s.csv")
    assert status.startswith("wrote")
    _, status = save_sheet(sheet, path)                 # only automatic labels: regenerated
    assert status.startswith("wrote")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited.loc[0, "O"] = "1"
    edited.to_csv(path, index=False)
    _, status = save_sheet(sheet, path)
    assert status.startswith("kept") and read_sheet(path).loc[0, "O"] == "1"

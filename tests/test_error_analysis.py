"""The error-analysis sheet: automatic labels (one main cause per row) on crafted cases, counts, validation."""
import json

import pandas as pd
import pytest

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.report.human.error_analysis import error_counts, error_sheet, read_sheet, write_sheet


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
    "1.png#1": "move the blue and yellow box to the bottom left box",   # one wrong colour, one right: MTE
    "1.png#2": "move the green can to the top right box",               # wrong bin (DE), can for bottle (MTE): DE
    "1.png#3": "move the orange and black ball to the lower right bin",  # no colour right: STE
    "2.png#0": "move the red can to the top left box",                  # no metadata: DE (and O) only
}


def test_automatic_labels_on_crafted_cases():
    sheet = error_sheet(PREDS, SCENES, n=100, seed=0).set_index("key")
    assert len(sheet) == 5
    def labels(k):
        return tuple(sheet.loc[k, c] for c in ("STE", "MTE", "DE", "SE", "O"))
    assert labels("1.png#0") == (0, 0, 0, 0, 0) and sheet.loc["1.png#0", "auto_cause"] == "correct"
    assert labels("1.png#1") == (0, 1, 0, 0, 0)
    assert labels("1.png#2") == (0, 0, 1, 0, 0)                     # one main cause: DE before MTE
    assert sheet.loc["1.png#2", "auto_cause"] == "DE" and "MTE: category 'can'" in sheet.loc["1.png#2", "auto_reasons"]
    assert labels("1.png#3") == (1, 0, 0, 0, 0)
    assert labels("2.png#0") == ("", "", 1, "", 0)
    assert sheet.loc["1.png#0", "auto_labels"] == "STE,MTE,DE,SE,O"
    assert sheet.loc["2.png#0", "auto_labels"] == "DE,O"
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
    assert counts.loc["STE", "count"] == 1 and counts.loc["STE", "ours"] == "1 (4 of 5 annotated)"
    assert counts.loc["MTE", "count"] == 1 and counts.loc["DE", "count"] == 2 and counts.loc["O", "ours"] == "0"
    assert counts.loc["DE", "labelled by"] == "automatic" and counts.loc["DE", "ours"] == "2"
    assert counts.loc["SE", "labelled by"] == "automatic" and counts.loc["SE", "ours"] == "0 (4 of 5 annotated)"
    assert counts.loc["total", "count"] == 4                         # 1 STE + 1 MTE + 2 DE, one per sample
    assert counts.loc["total", "ours"] == "4 (4 / 5)"
    # a human fills SE for the row without metadata and changes an automatic label: both count as human
    path = write_sheet(sheet, tmp_path / "sheet.csv")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited.loc[edited.key == "2.png#0", "SE"] = "1"
    edited.to_csv(path, index=False)
    counts = error_counts(read_sheet(path)).set_index("category")
    assert counts.loc["SE", "count"] == 1 and counts.loc["SE", "labelled by"] == "automatic + human"
    edited.loc[edited.key == "1.png#3", ["STE", "MTE"]] = ["0", "1"]       # the reviewer calls it minor
    edited.to_csv(path, index=False)
    counts = error_counts(read_sheet(path)).set_index("category")
    assert counts.loc["STE", "count"] == 0 and counts.loc["MTE", "count"] == 2
    assert counts.loc["MTE", "labelled by"] == "automatic + human"


def test_bad_label_names_file_line_and_field(tmp_path):
    path = write_sheet(error_sheet(PREDS, SCENES), tmp_path / "sheet.csv")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited.loc[1, "SE"] = "yes"
    edited.to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"sheet.csv: line 3: field 'SE'"):
        read_sheet(path)


def test_save_sheet_never_overwrites_human_labels(tmp_path):
    from crt_core.report.human.error_analysis import save_sheet

    sheet = error_sheet(PREDS, SCENES)
    path, status = save_sheet(sheet, tmp_path / "s.csv")
    assert status.startswith("wrote")
    _, status = save_sheet(sheet, path)                 # only automatic labels: regenerated
    assert status.startswith("wrote")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    no_meta = edited.index[edited.key == "2.png#0"][0]
    edited.loc[no_meta, "STE"] = "1"                    # a column the program left empty
    edited.to_csv(path, index=False)
    _, status = save_sheet(sheet, path)
    assert status.startswith("kept") and read_sheet(path).loc[no_meta, "STE"] == "1"
    path, status = save_sheet(sheet, tmp_path / "t.csv")
    edited = pd.read_csv(path, dtype=str, keep_default_na=False)
    edited.loc[0, "O"] = "1" if edited.loc[0, "O"] == "0" else "0"      # a changed automatic label
    edited.to_csv(path, index=False)
    assert save_sheet(sheet, path)[1].startswith("kept")


def test_error_table_has_the_papers_categories_and_numbers(tmp_path):
    from crt_core.report.tables.tables import PAPER_ERRORS, table_errors, to_markdown

    path = write_sheet(error_sheet(PREDS, SCENES), tmp_path / "sheet.csv")
    table = table_errors({}, path)
    frame = table.frame().set_index("category")
    assert frame.loc["SE", "meaning"] == "spatial referring expression error"
    assert frame.loc["STE", "meaning"].startswith("serious target object error")
    assert [frame.loc[c, "paper"] for c in PAPER_ERRORS] == ["22", "12", "0", "7", "2"]
    assert frame.loc["errors", "paper"] == "43" and frame.loc["errors", "ours"] == "4 (4 / 5)"
    assert frame.loc["samples with an error", "paper"] == "42 / 100"
    assert frame.loc["samples with an error", "ours"] == "4 / 5"
    text = to_markdown(table)
    assert "syntax" not in text.lower() and "main cause (priority STE, DE, SE, MTE, O" in text
    assert "Multi-label rule: a sample counts once in every category marked for it" in text


def test_several_categories_of_one_sample_count_as_errors_not_samples(tmp_path):
    """A person marked STE and SE on one sample and DE on another: 3 errors in 2 samples, stated so."""
    from crt_core.report.tables.tables import table_errors, to_markdown

    sheet = error_sheet(PREDS, SCENES)
    for c in ("STE", "MTE", "DE", "SE", "O"):
        sheet[c] = "0"
    sheet.loc[0, ["STE", "SE"]] = "1"
    sheet.loc[1, "DE"] = "1"
    sheet["auto_labels"] = sheet["auto_cause"] = ""
    path = write_sheet(sheet, tmp_path / "human.csv")
    counts = error_counts(read_sheet(path)).set_index("category")
    assert counts.loc["total", "count"] == 3 and counts.loc["samples with an error", "count"] == 2
    assert counts.loc["samples with an error", "labelled by"] == "1 with more than one category"
    text = to_markdown(table_errors({}, path))
    assert "add up to the errors (3), not to the samples with an error (2); 1 with more than one category" in text
    assert "'automatic' labels" not in text and "not annotated" not in text   # human labels, every column filled

"""The plateau study's rows, read from run folders: the curve against its plateau and against a stopping rule."""
from __future__ import annotations

import json

import pytest

from crt_core.errors import UserError
from crt_core.experiments.plateau_study import plateau_markdown, plateau_rows


def _run(folder, values, per_epoch=4, stop="patience"):
    (folder / "curves").mkdir(parents=True)
    with open(folder / "curves" / "valid.jsonl", "w", encoding="utf-8") as f:
        for i, v in enumerate(values):
            f.write(json.dumps({"epoch": (i + 1) / per_epoch, "value": v, "selection_metric": "CIDEr-D"}) + "\n")
    if stop:
        (folder / "summary.json").write_text(json.dumps({"stop_reason": stop, "train_samples": 100}))
    return folder


def test_rows_say_where_the_curve_flattens_and_what_a_shorter_rule_loses(tmp_path):
    rising = _run(tmp_path / "a", [10, 20, 40, 60, 80, 90, 95, 99, 100, 100, 99, 98], stop="patience")
    partial = _run(tmp_path / "b", [5, 6, 7, 8, 9, 10, 11, 12], stop=None)
    rows = plateau_rows({"A": rising, "B": partial}, {"A": (2, 0, 1.0), "B": (2, 0, 10.0)})
    a, b = rows
    assert (a["best"], a["best_epoch"], a["plateau_epoch"], a["stop"]) == (100, 2.25, 2.0, "patience")
    assert a["rule_stop_epoch"] == 1.0 and a["rule_best"] == 60 and a["rule_shortfall_pct"] == 40.0   # the cap
    assert b["stop"].startswith("stopped by hand") and b["last_epoch_gain_pct"] == 50.0           # 12 vs 8
    text = plateau_markdown(rows, "CIDEr-D", "patience 2, cap 1 epoch")
    assert "| A | 100 | 3.0 | patience | 100 | 2.25 | 2.0 |" in text and "patience 2, cap 1 epoch" in text


def test_a_missing_or_broken_curve_names_the_file(tmp_path):
    with pytest.raises(UserError, match="valid.jsonl: validation curve not found"):
        plateau_rows({"x": tmp_path}, {"x": (1, 0, 1.0)})
    (tmp_path / "curves").mkdir()
    (tmp_path / "curves" / "valid.jsonl").write_text('{"epoch": 1, "value": 2}\n{broken\n')
    with pytest.raises(UserError, match="valid.jsonl: line 2"):
        plateau_rows({"x": tmp_path}, {"x": (1, 0, 1.0)})
    (tmp_path / "curves" / "valid.jsonl").write_text('{"epoch": 1, "value": 2}\n{"epoch": 2, "value": NaN}\n')
    with pytest.raises(UserError, match="valid.jsonl: line 2: field 'value' must be a finite number"):
        plateau_rows({"x": tmp_path}, {"x": (1, 0, 1.0)})


def test_write_study_writes_one_table_per_rule_from_the_manifest(tmp_path):
    from crt_core.experiments.plateau_study import write_study

    _run(tmp_path / "a", [10, 50, 90, 100, 99, 98, 97, 96])
    manifest = {"metric": "CIDEr-D", "runs": {"A": "a"},
                "comparisons": [{"rule": "old", "rules": {"A": [1, 0, 0.5]}},
                                {"rule": "new", "rules": {"A": [4, 0, 9]}}]}
    (tmp_path / "runs.json").write_text(json.dumps(manifest))
    text = write_study(tmp_path).read_text()
    assert text.count("| A |") == 2 and "The rule compared: old." in text and "The rule compared: new." in text
    manifest["comparisons"][1]["rules"] = {}
    (tmp_path / "runs.json").write_text(json.dumps(manifest))
    with pytest.raises(UserError, match="runs.json: field 'A'"):
        write_study(tmp_path)

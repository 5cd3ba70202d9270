"""The rows that see no target (SAT, ORT, CRT (a)/(b)/(d)) are marked, with their distinct sentences and the
constant-sentence calibration row beside them, in the README's results table and in Tables II and III."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from crt_core.report.prose import readme_results
from crt_core.report.blind_rows import MARK, blind_label, blind_note, distinct_text, sees_target
from crt_core.report.tables.tables_methods import table_ablations, table_methods

CAL = {"constant sentence": {"BLEU4": 6.82, "ROUGE-L": 36.89, "METEOR": 15.43, "CIDEr-D": 19.6}}


def _df() -> pd.DataFrame:
    rows = []
    distinct = {("sat", "g"): (1, 2), ("ort", "g"): (1, 1), ("aben", "g"): (300, 310), ("crt", "g"): (390, 399),
                ("crt", "a"): (1, 2), ("crt", "b"): (2, 8), ("crt", "c"): (280, 330)}
    for (m, c), counts in distinct.items():
        for seed, n in enumerate(counts):
            rows.append({"run_id": f"p_{m}_{c}_s{seed}", "method": m, "condition": c, "seed": seed,
                         "BLEU4": 10.0, "ROUGE-L": 40.0, "METEOR": 20.0, "CIDEr-D": 30.0, "SPICE": None,
                         "distinct_sentences": n, "test_objects": 481, "test_images": 20})
    return pd.DataFrame(rows)


def test_which_rows_see_the_target():
    assert not sees_target("sat", "g") and not sees_target("ort", "g")
    assert [c for c in "abcdefg" if not sees_target("crt", c)] == ["a", "b", "d"]
    assert sees_target("aben", "g") and sees_target("crt-best", "g")
    assert blind_label("SAT", "sat", "g") == f"SAT {MARK}" and blind_label("CRT", "crt", "g") == "CRT"


def test_distinct_counts_and_the_note_come_from_the_runs():
    df = _df()
    assert distinct_text(df, "crt", "b") == "2-8 distinct sentences for 481 test objects"
    assert distinct_text(df, "ort", "g") == "1 distinct sentence for 481 test objects"
    assert distinct_text(df, "sat", "g", short=True) == "1-2 of 481"
    assert distinct_text(df.drop(columns="distinct_sentences"), "sat", "g") is None
    note = blind_note(df, CAL)
    assert note.startswith(f"{MARK} sees no target: SAT and ORT have no target input and CRT (a), (b) run without")
    assert "CRT (b): 2-8 distinct sentences for 481 test objects" in note and "(c)" not in note
    assert "BLEU4 6.8, ROUGE-L 36.9, METEOR 15.4, CIDEr-D 19.6" in note
    assert "missing (notebook 01 writes it)" in blind_note(df, "missing: run notebook 01")
    assert blind_note(df[df["method"].isin(["aben"]) | (df["condition"] == "c")], CAL) is None   # none is blind


def test_tables_mark_the_blind_rows_and_say_it(tmp_path: Path):
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"rows": CAL}))
    df = _df()
    t2 = table_methods(df, {}, cal, None)
    names = {r[0].text for r in t2.rows if r[1].text == "ours"}
    assert {f"SAT {MARK}", f"ORT {MARK}", "ABEN", "CRT"} <= names
    assert {r[0].text for r in t2.rows if r[1].text == "paper"} == {"SAT", "ABEN", "ORT", "CRT"}
    assert any(n.startswith(f"{MARK} sees no target: SAT and ORT") and "SAT: 1-2 distinct" in n for n in t2.notes)
    t3 = table_ablations(df, {}, None, calibration_file=cal)
    ours = {r[0].text for r in t3.rows if r[4].text == "ours"}
    assert {f"(a) {MARK}", f"(b) {MARK}", "(c)", "(g)"} <= ours
    note = next(n for n in t3.notes if n.startswith(MARK))
    assert "CRT (a), (b) run without the target stream" in note and "CIDEr-D 19.6" in note


def test_readme_table_marks_blind_rows_with_the_constant_sentence_beside_them(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(readme_results, "load_results", lambda results_dir, profile: _df())
    (tmp_path / "calibration").mkdir()
    (tmp_path / "calibration" / "p.json").write_text(json.dumps({"rows": CAL}))
    text = readme_results.methods_summary(tmp_path / "runs", "p")
    lines = text.splitlines()
    assert lines[0].endswith("| distinct sentences | seeds |")
    assert any(ln.startswith(f"| SAT {MARK} |") and "| 1-2 of 481 |" in ln for ln in lines)
    assert any(ln.startswith("| CRT |") and "| 390-399 of 481 |" in ln for ln in lines)
    assert "| [calibration] constant sentence | 6.8 | 36.9 | 15.4 | 19.6 |" in text
    assert f"{MARK} sees no target: SAT and ORT have no target input." in text
    assert "CRT (a)" not in text                           # the README table shows condition (g) only
    with pytest.raises(StopIteration):
        next(ln for ln in lines if ln.startswith("| ABEN ‡"))


def test_committed_readme_results_table_is_the_generators():
    """The README's results table (marks, distinct sentences, the constant row, the note) is methods_summary of
    the committed runs, never typed."""
    from crt_core.paths import project_root
    from crt_core.report.prose.readme_results import readme_block

    root = project_root()
    summary = readme_results.methods_summary(root / "results" / "runs", "default")
    if not summary:
        pytest.skip("no committed default runs")
    assert summary in readme_block(root / "README.md")
    assert f"| SAT {MARK} |" in summary and f"| ORT {MARK} |" in summary


def test_the_note_states_the_blind_rows_own_stopping_rule_from_the_runs():
    df = _df()
    assert "stop after" not in blind_note(df, CAL)                       # runs that predate the record
    blind = [not sees_target(m, c) for m, c in zip(df["method"], df["condition"])]
    df["patience"] = [4 if b else 12 for b in blind]
    df["min_evals"] = [4 if b else 8 for b in blind]
    note = blind_note(df, CAL)
    assert note.endswith("Their runs stop after 4 validations without a new best (at least 4 in all), the other "
                         "rows after 12 validations without a new best (at least 8 in all): a model that cannot "
                         "tell the objects apart is judged on its first validations.")
    df["patience"], df["min_evals"] = 12, 8                                # one rule for all: nothing to say
    assert "stop after" not in blind_note(df, CAL)


def test_a_run_that_sees_no_target_takes_the_blind_stopping_rule():
    from crt_core.config import DEFAULT_PATIENCE, TrainConfig, get_profile, sees_target as sees
    from crt_core.training.plateau import run_train_config

    cfg = TrainConfig(patience=12, min_evals=8, blind_patience=4, blind_min_evals=4)
    blind = run_train_config(cfg, "sat", 100, sees_target=False)
    assert (blind.patience, blind.min_evals) == (4, 4)
    seeing = run_train_config(cfg, "crt", 100, sees_target=True)
    assert (seeing.patience, seeing.min_evals) == (12, 8)
    unset = run_train_config(TrainConfig(patience=12, min_evals=8), "sat", 100, sees_target=False)
    assert (unset.patience, unset.min_evals) == (12, 8)
    assert not sees("ort", ("context",)) and not sees("crt", ("context", "destination")) and sees("aben", ())
    t = get_profile("default").train
    assert (t.blind_patience, t.blind_min_evals) == (4, 4) and (t.patience, t.min_evals) == (DEFAULT_PATIENCE, 8)
    assert DEFAULT_PATIENCE > t.blind_patience            # the runs that see the target are judged longer


def test_the_note_says_which_blind_rows_beat_the_constant_and_when_their_checkpoints_were_chosen():
    """The constant row is the best training sentence tried, by train CIDEr-D, not the best constant: a blind
    row that scores above it is said so, with both numbers; the selected checkpoints' epochs come from the runs."""
    from crt_core.report.blind_rows import above_constant_text, early_checkpoint_text
    from crt_core.report.prose.sentence_check import unsupported_numbers, wrong_comparisons

    df = _df()
    df.loc[df["method"] == "sat", "CIDEr-D"] = [26.0, 27.8]
    note = blind_note(df, CAL)
    assert "SAT BLEU4 10.0 against 6.8, CIDEr-D 26.9 against 19.6" in note
    assert "not the best a constant sentence can score" in note
    below = df.assign(**{"CIDEr-D": 10.0, "BLEU4": 5.0})
    assert above_constant_text(below, [("sat", "g"), ("ort", "g")], CAL) is None
    assert "Their one or few sentences score above" not in blind_note(below, CAL)
    assert early_checkpoint_text(df, [("sat", "g")]) is None                # runs without the record
    df["best_epoch"] = [0.125 + 0.25 * i for i in range(len(df))]
    text = early_checkpoint_text(df, [("sat", "g"), ("ort", "g")])
    sat = df[df["method"] == "sat"]["best_epoch"]
    assert f"SAT at epoch {sat.min():.2f}-{sat.max():.2f}" in text and "not input-blindness alone" in text
    assert "those of the runs that see the target at epoch 1.12-3.38" in text
    late = early_checkpoint_text(df, [("sat", "g"), ("crt", "a")])              # (a) ends after ABEN's first
    assert "not input-blindness alone" not in late and late.endswith("at epoch 1.12-3.38.")
    assert unsupported_numbers(text, df["best_epoch"], derived=[]) == [] and not wrong_comparisons(text)
    planted = text.replace(f"{sat.min():.2f}", "0.99", 1)
    assert unsupported_numbers(planted, df["best_epoch"], derived=[])

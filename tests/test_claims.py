"""The claims table: exact corpus BLEU-4 from per-object statistics, the seeds bootstrap, verdicts, the cached
object scores, the README paragraph made from the table, and Tables II/III's units, calibration and id columns."""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from crt_core.evaluation.bootstrap import paired_seeds_bootstrap
from crt_core.report.tables.claims import claim_rows, metric_claims, table_claims, verdict, verdict_counts
from crt_core.evaluation.object_scores import (CACHE_VERSION, OBJECT_SCORES_FILE, bleu_statistics, corpus_bleu4,
                                               metric_statistic, object_vectors, run_object_scores)
from crt_core.report.prose.readme_results import BEGIN, END, readme_block, results_paragraph, update_readme
from crt_core.report.tables.table_format import to_latex, to_markdown
from crt_core.report.tables.tables_methods import per_seed_table, table_ablations, table_methods

CANDS = {"1.png#0": "move the red can to the top left box", "1.png#1": "put the blue cup in the box",
         "2.png#0": "take the white and white bottle", "2.png#1": "a", "3.png#0": "the green marker to the right bin"}
REFS = {"1.png#0": ["put the red can in the upper left bin", "move the red can to the top left box"],
        "1.png#1": ["put the blue cup into the lower right box please now"],
        "2.png#0": ["take the white bottle to the left box", "move the bottle"],
        "2.png#1": ["grab the yellow sachet", "the sachet goes top right"],
        "3.png#0": ["move the green marker to the right bin", "the green pen to the top right box"]}


def test_corpus_bleu4_from_statistics_equals_pycocoevalcap() -> None:
    from pycocoevalcap.bleu.bleu import Bleu

    with contextlib.redirect_stdout(io.StringIO()):
        corpus, _ = Bleu(4).compute_score({k: REFS[k] for k in CANDS}, {k: [v] for k, v in CANDS.items()}, verbose=0)
    stats = np.stack([bleu_statistics(CANDS[k], REFS[k]) for k in CANDS])
    assert float(corpus_bleu4(stats.sum(0))) == pytest.approx(corpus[3], rel=1e-12)
    sub = ["1.png#0", "2.png#0", "2.png#0"]          # a resample with a repeat: the same as scoring it repeated
    with contextlib.redirect_stdout(io.StringIO()):
        part, _ = Bleu(4).compute_score({str(i): REFS[k] for i, k in enumerate(sub)},
                                        {str(i): [CANDS[k]] for i, k in enumerate(sub)}, verbose=0)
    assert float(corpus_bleu4(stats[[0, 2, 2]].sum(0))) == pytest.approx(part[3], rel=1e-12)


def test_seeds_bootstrap_point_is_the_seed_mean_and_shares_draws() -> None:
    keys = [f"{i}.png#{j}" for i in range(12) for j in range(4)]
    a1 = {k: np.array([2.0, 1.0]) for k in keys}
    a2 = {k: np.array([4.0, 1.0]) for k in keys}
    b = {k: np.array([1.0, 1.0]) for k in keys}
    res = paired_seeds_bootstrap([a1, a2], [b], metric_statistic("CIDEr-D"), n_boot=200)
    assert res["diff"] == pytest.approx(2.0) and res["low"] == pytest.approx(2.0) and res["high"] == pytest.approx(2.0)
    assert res["n_images"] == 12 and res["n_samples"] == 48
    noisy = {k: np.array([float(hash(k) % 3), 1.0]) for k in keys}
    res = paired_seeds_bootstrap([noisy], [noisy], metric_statistic("ROUGE-L"), n_boot=200)
    assert res["diff"] == res["low"] == res["high"] == 0.0          # the same draws on both sides
    with pytest.raises(ValueError, match="share no sample"):
        paired_seeds_bootstrap([{"1.png#0": np.ones(2)}], [{"2.png#0": np.ones(2)}], metric_statistic("METEOR"))


def test_verdicts_follow_the_papers_direction() -> None:
    assert verdict(5.0, 1.0, 3.0) == "holds" and verdict(5.0, -1.0, 3.0) == "not shown"
    assert verdict(5.0, -3.0, -1.0) == "contradicted"
    assert verdict(-0.3, -3.0, -1.0) == "holds" and verdict(-0.3, 1.0, 3.0) == "contradicted"
    assert verdict(0.0, 0.5, 1.0) == "holds"                  # a tie in the paper is tested as "a above b"
    pairs = {(a, b) for a, b, _, _ in metric_claims()}
    assert len(pairs) == 3 + 6 + 2 + 1                        # (g) vs (f) is one row for two statements
    assert (("crt", "f"), ("crt", "c")) in pairs and (("crt", "e"), ("crt", "c")) in pairs


# ------------------------------------------------------------------------------------------------ fake runs
def _fake_scores(keys: list[str], level: float, spread: float) -> dict:
    rng = np.random.default_rng(int(level * 10))
    vals = level + spread * rng.standard_normal(len(keys))
    return {"keys": keys, "bleu_stats": [[8, 8, 8, 7, 6, 5, min(8, max(0, round(v / 10))), 5, 4, 3] for v in vals],
            "ROUGE-L": vals.tolist(), "METEOR": vals.tolist(), "CIDEr-D": vals.tolist()}


def _fake_run(root: Path, method: str, cond: str, seed: int, level: float) -> None:
    d = root / f"fake_{method}_{cond}_s{seed}"
    d.mkdir(parents=True)
    keys = [f"{i}.png#{j}" for i in range(10) for j in range(5)]
    (d / "run.json").write_text(json.dumps({"profile": "fake", "method": method, "condition": cond, "seed": seed}))
    (d / "metrics.json").write_text(json.dumps({"BLEU4": level, "CIDEr-D": level, "unique_id_share": level / 2,
                                                "unique_id_reference_share": 60.0}))
    preds = "".join(json.dumps({"key": k, "dest_box": "tl", "prediction": f"x {method}", "references": ["y"]}) + "\n"
                    for k in keys)
    (d / "predictions.jsonl").write_text(preds)
    scores = _fake_scores(keys, level, 3.0)
    scores.update({"version": CACHE_VERSION, "predictions_sha256": hashlib.sha256(preds.encode()).hexdigest()})
    (d / OBJECT_SCORES_FILE).write_text(json.dumps(scores))


@pytest.fixture()
def runs(tmp_path: Path) -> Path:
    root = tmp_path / "results" / "runs"
    levels = {("sat", "g"): 10.0, ("aben", "g"): 60.0, ("ort", "g"): 10.0, ("crt", "g"): 60.0}
    for (m, c), level in levels.items():
        for seed in (0, 1):
            _fake_run(root, m, c, seed, level + seed)
    return root


def _claims(runs: Path):
    from crt_core.experiments.results import load_results

    df = load_results(runs, "fake")
    prov = {"profile": "default", "commit": "abc1234"}
    rows = claim_rows(runs, df, prov, None, None, None, n_boot=300)
    return df, rows, table_claims(rows, prov, n_boot=300)


def test_claims_from_cached_object_scores(runs: Path) -> None:
    _, rows, table = _claims(runs)
    by = {(r.claim, r.metric): r for r in rows}
    assert by[("CRT above SAT", "CIDEr-D")].verdict == "holds"
    assert by[("CRT above SAT", "CIDEr-D")].ours == pytest.approx(50.0, abs=1.5)
    assert by[("CRT above ABEN", "ROUGE-L")].verdict in ("not shown", "contradicted")     # the same level
    assert by[("CRT above SAT", "BLEU4")].ours > 0                                         # from n-gram stats
    assert by[("CRT (g) above (a)", "CIDEr-D")].verdict == "no data"
    assert "no finished run of CRT (a)" in by[("CRT (g) above (a)", "CIDEr-D")].detail
    assert by[("CRT above ABEN", "MOS")].verdict == "no data" and "ratings" in by[("CRT above ABEN", "MOS")].detail
    assert by[("every claim above", "SPICE")].verdict == "n/a"
    counts = verdict_counts(table)
    assert sum(map(len, counts.values())) == len(rows)
    assert "Scoring unit: object" in to_markdown(table) and r"\begin{tabular}" in to_latex(table)


def test_a_row_states_the_papers_direction_where_its_numbers_reverse_the_group_claim(runs: Path) -> None:
    """Table II has ABEN ahead of CRT on BLEU-4, against "CRT above the baselines": that row is named "ABEN above
    CRT", its paper and ours columns are ABEN − CRT, so its verdict reads on that name. No row carries a negative
    paper difference."""
    from crt_core.report.tables.claims import reversed_claim

    _, rows, _ = _claims(runs)
    by = {(r.claim, r.metric): r for r in rows}
    assert ("CRT above ABEN", "BLEU4") not in by
    row = by[("ABEN above CRT", "BLEU4")]
    assert row.paper > 0 and row.group == "CRT above the baselines (Table II)"
    crt = by[("CRT above ABEN", "ROUGE-L")]
    assert row.ours is not None and crt.ours is not None
    assert "ABEN (g) ahead of CRT (g)" in row.detail and "ahead of" not in crt.detail
    assert all(r.paper is None or r.paper >= 0 for r in rows)
    assert reversed_claim("CRT (g) above (f)") == "(f) above CRT (g)"
    with pytest.raises(ValueError, match="A above B"):
        reversed_claim("CRT beats ABEN")


def test_paper_evidence_column_weighs_the_papers_own_numbers(runs: Path) -> None:
    """Welch's t on the paper's mean ± std over its 5 runs: (g) − (f) on CIDEr-D (+4.5, stds 12.0 and 6.1, t 0.75)
    is not separated by the paper itself; CRT − SAT on CIDEr-D (+81.2, stds 12.0 and 0.7) is."""
    from crt_core.report.tables.claims import (CLAIMS_HEADER, NOT_SEPARATED, SEPARATED, not_separated_in_paper,
                                               paper_evidence)

    _, rows, table = _claims(runs)
    by = {(r.claim, r.metric): r for r in rows}
    assert by[("CRT (g) above (f)", "CIDEr-D")].paper_evidence.startswith(f"{NOT_SEPARATED} (t = +0.75, df 5.9")
    assert by[("CRT above SAT", "CIDEr-D")].paper_evidence.startswith(f"{SEPARATED} (t = +15.")
    assert by[("CRT (g) above (f)", "BLEU4")].paper_evidence.startswith(f"{NOT_SEPARATED} (t = +0.00")   # a tie
    assert by[("CRT above ABEN", "MOS")].paper_evidence.startswith(SEPARATED)
    assert by[("serious target errors outnumber minor ones", "STE − MTE")].paper_evidence == "—"
    col = CLAIMS_HEADER.index("paper's own evidence (Welch)")
    assert table.header[col] == CLAIMS_HEADER[col] and any("Welch" in n for n in table.notes)
    names = not_separated_in_paper(table)
    assert "CRT (g) above (f) on CIDEr-D" in names and "CRT above SAT on CIDEr-D" not in names
    # a planted pair the paper does separate reads so; swap its std for a wide one and it no longer does
    assert paper_evidence((20.0, 1.0), (10.0, 1.0)).startswith(SEPARATED)
    assert paper_evidence((20.0, 30.0), (10.0, 1.0)).startswith(NOT_SEPARATED)


def test_readme_paragraph_marks_claims_the_paper_does_not_separate(runs: Path) -> None:
    from crt_core.report.tables.claims import NOT_SEPARATED, not_separated_in_paper

    _, rows, table = _claims(runs)
    paragraph = results_paragraph(table)
    unseparated = not_separated_in_paper(table)
    failing = [f"{r.claim} on {r.metric}" for r in rows if r.verdict in ("not shown", "contradicted")]
    marked = [n for n in failing if n in unseparated]
    for name in failing:
        assert (f"{name} (†)" in paragraph) == (name in unseparated)
    if marked:
        assert f"(†) {len(marked)} of these the paper's own numbers do not separate" in paragraph
    assert NOT_SEPARATED not in paragraph or "(†)" in paragraph
    # planted: one unseparated "not shown" and one separated "contradicted" row
    from crt_core.report.tables.claims import ClaimRow

    planted = [ClaimRow("X above Y", "g", "CIDEr-D", 4.5, 1.0, -1.0, 3.0, "not shown", "",
                        f"{NOT_SEPARATED} (t = +0.75)"),
               ClaimRow("Z above W", "g", "BLEU4", 5.0, -2.0, -3.0, -1.0, "contradicted", "", "separated (t = +9)")]
    text = results_paragraph(table_claims(planted, {"profile": "p", "commit": "c"}, n_boot=10))
    assert "Not shown: X above Y on CIDEr-D (†)." in text
    assert "Contradicted: Z above W on BLEU4: here W is ahead of Z by 2.0 (95% CI 1.0 to 3.0); the paper's Z lead " \
        "of +5.0." in text
    assert "(†) 1 of these the paper's own numbers do not separate either" in text


def test_object_scores_cache_is_used_and_invalidated(runs: Path) -> None:
    run = runs / "fake_crt_g_s0"
    cached = run_object_scores(run, scorer=object())             # the cache is valid: the scorer is not touched
    assert cached["keys"][0] == "0.png#0" and len(object_vectors(cached, "BLEU4")["0.png#0"]) == 10
    with open(run / "predictions.jsonl", "a") as f:
        f.write("\n")                                             # a changed file: the cache is stale

    class Boom:
        def score(self, *a, **k):
            raise RuntimeError("rescored")
    with pytest.raises(RuntimeError, match="rescored"):
        run_object_scores(run, scorer=Boom())


def test_readme_paragraph_is_made_from_the_claims_table(runs: Path, tmp_path: Path) -> None:
    _, rows, table = _claims(runs)
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nintro\n\n{BEGIN}\nold hand-written text\n{END}\n\nafter\n")
    paragraph = results_paragraph(table)
    assert update_readme(readme, paragraph) and not update_readme(readme, paragraph)
    text = readme.read_text()
    assert "old hand-written" not in text and text.endswith(f"{END}\n\nafter\n")
    block = readme_block(readme)
    assert block == paragraph.strip()
    n = {v: sum(r.verdict == v for r in rows) for v in ("holds", "not shown", "contradicted")}
    verb = (lambda k: "is" if k == 1 else "are")
    assert f"**{n['holds']} hold" in block
    assert f"**{n['contradicted']} {verb(n['contradicted'])} contradicted**" in block
    bad = tmp_path / "no_markers.md"
    bad.write_text("nothing here")
    with pytest.raises(ValueError, match="no_markers.md"):
        update_readme(bad, paragraph)


def test_repository_readme_matches_its_claims_table() -> None:
    """Once paper_tables/default/claims.md exists, the README's paragraph is results_paragraph of that committed
    table (read back from its Markdown) and the annotation sheet, and its counts add up: the paper's claims and
    the repository's own rows make the tested rows."""
    from crt_core.paths import project_root
    from crt_core.report.tables.claims_tally import claims_table_from_markdown, claim_lines, is_own

    root = project_root()
    claims_md, readme = root / "paper_tables" / "default" / "claims.md", root / "README.md"
    block = readme_block(readme)
    if not claims_md.is_file():
        pytest.skip("paper_tables/default/claims.md not generated yet (the clean rerun writes it)")
    table = claims_table_from_markdown(claims_md)
    sheet = root / "results" / "error_analysis" / "default_sheet.csv"
    assert block.endswith(results_paragraph(table, "paper_tables/default/claims.md", sheet_csv=sheet))
    tested = [ln for ln in claim_lines(table) if ln.verdict in ("holds", "not shown", "contradicted")]
    own = [ln for ln in tested if is_own(ln)]
    assert f"tests {len(tested)} rows: {len(tested) - len(own)} of the paper's claims" in block
    paper_holds = sum(ln.verdict == "holds" and not is_own(ln) for ln in tested)
    assert f"**{paper_holds} hold" in block


def test_the_tally_separates_own_rows_names_trivial_claims_and_both_margins(tmp_path: Path) -> None:
    """Planted rows: a repository row is counted apart, an error claim whose side b is 0 in the sheet is named
    as trivial (with the sheet's spatial-expression count), a contradicted row carries both margins, and the
    numbers are the rows'; a wrong number is caught."""
    from crt_core.report.tables.claims import ClaimRow, NOT_SEPARATED
    from crt_core.report.tables.claims_tally import claims_table_from_markdown
    from crt_core.report.prose.sentence_check import unsupported_numbers

    rows = [ClaimRow("CRT above ABEN", "g", "CIDEr-D", 78.4, 13.6, 9.6, 17.5, "holds", "", "separated (p = 1e-4)"),
            ClaimRow("ABEN above CRT", "g", "BLEU4", 0.3, -10.3, -11.3, -9.3, "contradicted", "",
                     f"{NOT_SEPARATED} (t = +0.49, df 7.3, p = 0.64)"),
            ClaimRow("CRT above SAT", "g", "BLEU4", 5.3, 11.7, 10.2, 13.3, "holds", "", "separated"),
            ClaimRow("serious target errors outnumber spatial-expression errors", "errors", "STE − SE", 15.0, 28.0,
                     19.8, 35.0, "holds"),
            ClaimRow("[ours] CRT + all the variants above CRT (g)", "ours", "unique id. (look-alikes)", None, 31.6,
                     22.6, 40.0, "holds"),
            ClaimRow("CRT above ABEN", "MOS", "MOS", 1.4, detail="no data")]
    sheet = tmp_path / "sheet.csv"
    pd.DataFrame({"generated": ["move the red can to the top left box", "put the cup left of the box in the bin"],
                  "STE": [1, 0], "MTE": [0, 0], "DE": [0, 0], "SE": [0, 0], "O": [0, 0]}).to_csv(sheet, index=False)
    table = table_claims(rows, {"profile": "p", "commit": "c"}, n_boot=10)
    md = tmp_path / "claims.md"
    md.write_text(to_markdown(table))
    text = results_paragraph(claims_table_from_markdown(md), sheet_csv=sheet)
    assert text == results_paragraph(table, sheet_csv=sheet)            # the Markdown reads back the same
    assert "tests 5 rows: 4 of the paper's claims" in text and "1 of this repository's own" in text
    assert "Of the paper's 4, **3 hold**, **0 are not shown** and **1 is contradicted**." in text
    assert "here CRT is ahead of ABEN by 10.3 (95% CI 9.3 to 11.3); the paper's ABEN lead of +0.3 is inside " \
        "its own spread (its numbers do not separate the two: Welch p = 0.64)" in text
    assert "1 holds only trivially: serious target errors outnumber spatial-expression errors (SE is 0 in all 2 " \
        "sampled outputs (1 of them holds a spatial expression at all)" in text
    assert "1 of those that hold compares with a side that sees no target (SAT;" in text
    assert "[ours] CRT + all the variants above CRT (g) on unique id. (look-alikes) holds" in text
    values = [r.paper for r in rows if r.paper] + [abs(v) for r in rows for v in (r.ours, r.low, r.high) if v] \
        + [0.64, 0.05, 2, 5, 4, 3, 1, 0, 7.3, 0.49, 1e-4, 95]
    assert unsupported_numbers(text, values) == [], text
    assert unsupported_numbers(text.replace("by 10.3", "by 12.3"), values)


# ------------------------------------------------------------------------------------------------ Tables II, III
def _fake_df(with_instruction: bool) -> pd.DataFrame:
    rows = []
    for m, c in (("sat", "g"), ("aben", "g"), ("ort", "g"), ("crt", "g"), ("crt", "a")):
        for seed in (0, 1):
            row = {"run_id": f"fake_{m}_{c}_s{seed}", "method": m, "condition": c, "seed": seed, "BLEU4": 10.0 + seed,
                   "ROUGE-L": 40.0, "METEOR": 20.0, "CIDEr-D": 50.0 if m == "crt" else 20.0, "SPICE": None,
                   "unique_id_share": 30.0 + seed, "unique_id_reference_share": 70.0}
            if with_instruction:
                row.update({"BLEU4@instruction": 5.0 + seed, "CIDEr-D@instruction": 25.0, "ROUGE-L@instruction": 30.0,
                            "METEOR@instruction": 15.0})
            rows.append(row)
    return pd.DataFrame(rows)


def test_table2_both_units_calibration_and_identification(tmp_path: Path) -> None:
    cal = tmp_path / "fake.json"
    cal.write_text(json.dumps({"rows": {"constant sentence": {"BLEU4": 3.0, "ROUGE-L": 30.0, "METEOR": 10.0,
                                                              "CIDEr-D": 5.0},
                                        "human leave-one-out": {"BLEU4": 50.0, "ROUGE-L": 70.0, "METEOR": 40.0,
                                                                "CIDEr-D": 300.0}}}))
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"test_references": {"target_accuracy": 74.5}}))
    t = table_methods(_fake_df(True), {}, cal, report)
    col = {h: i for i, h in enumerate(t.header)}
    row = {(r[0].text, r[1].text, r[2].text): r for r in t.rows}
    assert row[("CRT", "ours", "instruction")][col["BLEU4"]].text == "5.5 ± 0.7"
    assert row[("CRT", "ours", "object")][col["BLEU4"]].text == "10.5 ± 0.7"
    assert row[("CRT", "ours", "instruction")][col["SPICE"]].text.startswith("n/a")
    assert row[("[ours] constant sentence", "calibration", "object")][col["CIDEr-D"]].text == "5.0"
    assert row[("[ours] nearest-neighbour copy", "calibration", "object")][col["BLEU4"]].text.startswith("missing")
    ref = next(r for r in t.rows if r[0].text == "[ours] test references")
    assert ref[col["[ours] unique id. (look-alikes)"]].text == "70.0"
    assert ref[col["[ours] listener target"]].text == "74.5"
    assert row[("CRT", "ours", "object")][col["[ours] unique id. (look-alikes)"]].text == "30.5 ± 0.7"
    assert row[("CRT", "ours", "object")][col["[ours] listener target"]].text == "missing (no listener.json or stale)"
    # the human leave-one-out row says its own unit, and neither it nor the references' row is called a ceiling
    from crt_core.report.tables.tables_methods import LOO_UNIT, REFERENCE_VALUES

    loo = next(r for r in t.rows if r[0].text == "[ours] human leave-one-out")
    assert loo[2].text == LOO_UNIT and "n − 1" in LOO_UNIT and ref[1].text == REFERENCE_VALUES
    assert not any(c.text == "ceiling" for r in t.rows for c in r)
    assert not any("the ceiling" in n or "human ceiling" in n for n in t.notes)
    assert any("not a ceiling for the methods" in n for n in t.notes)
    assert any("a method can score above the references" in n for n in t.notes)
    t3 = table_ablations(_fake_df(True), {}, report)
    assert next(r for r in t3.rows if r[0].text == "[ours] test references")[4].text == REFERENCE_VALUES
    assert not any("as the ceiling" in n for n in t3.notes)
    plain = table_methods(_fake_df(False), {}, None, None)
    inst = next(r for r in plain.rows if r[0].text == "CRT" and r[2].text == "instruction")
    assert inst[col["CIDEr-D"]].text.startswith("missing")
    assert next(r for r in plain.rows if r[0].text == "[ours] constant sentence")[col["BLEU4"]].text == \
        "missing: run notebook 01"


def test_table3_and_per_seed_tables() -> None:
    df = _fake_df(True)
    t3 = table_ablations(df, {}, None)
    col = {h: i for i, h in enumerate(t3.header)}
    assert next(r for r in t3.rows if r[0].text == "(e)" and r[4].text == "paper")[col["CIDEr-D"]].text == "81.8 ± 7.0"
    assert next(r for r in t3.rows if r[0].text == "(a) ‡" and r[4].text == "ours")[col["CIDEr-D"]].text == "50.0 ± 0.0"
    assert any("Scoring unit: object" in n for n in t3.notes)
    per = per_seed_table(df, {}, "table2_methods_per_seed")
    assert [r[0].text for r in per.rows] == ["SAT", "SAT", "ABEN", "ABEN", "ORT", "ORT", "CRT", "CRT"]
    assert "BLEU4 (instruction)" in per.header
    per3 = per_seed_table(df, {}, "table3_ablations_per_seed")
    assert {r[0].text for r in per3.rows} == {"(a)", "(g)"} and per3.rows[0][3].text == "10.0"


def test_write_all_tables_rewrites_the_readme_only_for_default(tmp_path: Path) -> None:
    from crt_core.report.tables.tables import write_all_tables

    readme = tmp_path / "README.md"
    readme.write_text(f"{BEGIN}\nhand-written\n{END}\n")
    runs = tmp_path / "runs"
    runs.mkdir()
    written = write_all_tables(runs, tmp_path / "pt", "smoke", readme=readme)
    assert "hand-written" in readme.read_text() and (tmp_path / "pt" / "smoke" / "claims.md") in written
    written = write_all_tables(runs, tmp_path / "pt", "default", readme=readme)
    assert readme not in written and len(written) == 20          # the notebook checks 2 files per table
    block = readme_block(readme)
    assert "hand-written" not in block and "**0 hold**" in block
    assert (tmp_path / "pt" / "default" / "claims.md").read_text().count("no data") > 10


def test_a_stale_listener_score_is_dropped(runs: Path) -> None:
    from crt_core.evaluation.object_scores import predictions_sha256
    from crt_core.report.tables.tables_methods import drop_stale_listener
    from crt_core.experiments.results import load_results

    fresh, stale = runs / "fake_crt_g_s0", runs / "fake_crt_g_s1"
    for run in (fresh, stale):
        (run / "listener.json").write_text(json.dumps({"listener_target_accuracy": 50.0,
                                                       "predictions_sha256": predictions_sha256(run / "predictions.jsonl")}))
    with open(stale / "predictions.jsonl", "a") as f:
        f.write("\n")
    df = drop_stale_listener(load_results(runs, "fake"), runs).set_index("run_id")
    assert df.loc["fake_crt_g_s0", "listener_target_accuracy"] == 50.0
    assert pd.isna(df.loc["fake_crt_g_s1", "listener_target_accuracy"])


def test_identification_claims_bootstrap_the_look_alike_hits_over_images(tmp_path):
    """(g) singles out a look-alike that (f) does not; the variant row says no data without its runs."""
    import pandas as pd

    from crt_core.data.records import BBox, Scene, SceneObject
    from crt_core.report.tables.claims import identification_claim_rows

    def obj(x, colour="red"):
        meta = {"category": "can", "colours": [colour], "bin": "bl", "ambiguous": colour == "red"}
        return SceneObject(BBox(x, 400, 40, 40), "tr", ["move the red can to the top right box"],
                           extra={"synthetic": meta})

    scenes = [Scene(f"{i}.png", [obj(100), obj(200), obj(300, "blue")]) for i in range(3)]
    left = "move the left red can to the top right box"
    plain = "move the red can to the top right box"
    runs = {"x_crt_g_s0": left, "x_crt_f_s0": plain}
    for run_id, sentence in runs.items():
        d = tmp_path / run_id
        d.mkdir()
        lines = [{"key": f"{i}.png#{j}", "dest_box": "tr", "prediction": sentence if j == 0 else plain,
                  "references": ["x"]} for i in range(3) for j in range(3)]
        (d / "predictions.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    df = pd.DataFrame([{"run_id": "x_crt_g_s0", "method": "crt", "condition": "g"},
                       {"run_id": "x_crt_f_s0", "method": "crt", "condition": "f"}])
    thesis, variant, variant_thesis = identification_claim_rows(tmp_path, df, "x", n_boot=200, scenes=scenes)
    assert thesis.ours == pytest.approx(50.0)             # 6 look-alike targets: (g) gets 3, (f) none
    assert thesis.low > 0 and thesis.verdict == "holds"
    assert "6 look-alike targets, 3 images" in thesis.detail
    assert variant.verdict == "no data" and "crt-best" in variant.detail
    assert variant_thesis.verdict == "no data" and variant_thesis.detail == (
        "no data: no finished run of crt-best (g) or crt-best (f)")
    none = identification_claim_rows(tmp_path, df, "not-a-profile", n_boot=200)
    assert all(r.verdict == "no data" and "not-a-profile" in r.detail for r in none)


def _look_alike_scenes():
    """Three hand-made scenes of two red cans (look-alikes of each other) and a blue cup."""
    from crt_core.data.records import BBox, Scene, SceneObject

    def obj(x, colour="red"):
        meta = {"category": "can", "colours": [colour], "bin": "bl", "ambiguous": colour == "red"}
        return SceneObject(BBox(x, 400, 40, 40), "tr", ["move the red can to the top right box"],
                           extra={"synthetic": meta})

    return [Scene(f"{i}.png", [obj(100), obj(200), obj(300, "blue")]) for i in range(3)]


def _write_predictions(root: Path, run_id: str, first_object: str) -> None:
    """A run folder whose sentence for each scene's first object is ``first_object``, the plain one elsewhere."""
    plain = "move the red can to the top right box"
    d = root / run_id
    d.mkdir()
    lines = [{"key": f"{i}.png#{j}", "dest_box": "tr", "prediction": first_object if j == 0 else plain,
              "references": ["x"]} for i in range(3) for j in range(3)]
    (d / "predictions.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))


def test_the_thesis_on_variant_best_compares_its_g_runs_with_its_f_runs_and_is_the_repositorys_own(tmp_path):
    """The row "[ours] CRT + all the variants (g) above (f)": variant best's (g) runs against its (f) runs (never
    the faithful CRT's (f)), each side's hits averaged over its seeds per look-alike target, paired bootstrap over
    images; "no data" with the reason while the (f) runs are missing; the tally counts it as the repository's own."""
    from crt_core.report.tables.claims import identification_claim_rows
    from crt_core.report.tables.claims_tally import claim_lines, claims_table_from_markdown, is_own
    from crt_core.report.prose.readme_results import results_paragraph

    left, plain = "move the left red can to the top right box", "move the red can to the top right box"
    runs = {"x_crt-best_g_s0": left, "x_crt-best_g_s1": plain, "x_crt-best_f_s0": plain, "x_crt-best_f_s1": plain,
            "x_crt_f_s0": left}                   # the faithful (f) identifies: it must not enter the variant's row
    for run_id, sentence in runs.items():
        _write_predictions(tmp_path, run_id, sentence)
    rows = [{"run_id": r, "method": r.split("_")[1], "condition": r.split("_")[2]} for r in runs]
    df = pd.DataFrame(rows)
    row = identification_claim_rows(tmp_path, df, "x", n_boot=200, scenes=_look_alike_scenes())[-1]
    assert row.claim == "[ours] CRT + all the variants (g) above (f)" and "thesis" in row.group
    assert row.ours == pytest.approx(25.0)                # (g): 3 of 6 targets in one seed of two; (f): none
    assert row.low >= 0 and "seeds 2/2, 6 look-alike targets, 3 images" in row.detail
    without_f = df[~((df["method"] == "crt-best") & (df["condition"] == "f"))]
    none = identification_claim_rows(tmp_path, without_f, "x", n_boot=200, scenes=_look_alike_scenes())[-1]
    assert none.verdict == "no data" and none.detail == "no data: no finished run of crt-best (f)"

    table = table_claims([row, none], {"profile": "p", "commit": "c"}, n_boot=200)
    md = tmp_path / "claims.md"
    md.write_text(to_markdown(table))
    lines = claim_lines(claims_table_from_markdown(md))
    assert [is_own(ln) for ln in lines] == [True, True]
    text = results_paragraph(table)
    assert "0 of the paper's claims" in text and "1 of this repository's own" in text
    assert f"[ours] CRT + all the variants (g) above (f) on unique id. (look-alikes) {row.verdict}" in text


def test_listener_rows_name_the_test_references_without_calling_them_a_ceiling():
    from crt_core.experiments.augmentation_study import listener_report_table

    acc = {"n": 10, "target_accuracy": 50.0, "dest_accuracy": 90.0, "both_accuracy": 45.0}
    table = listener_report_table({"train": acc, "valid": acc, "test_references": acc,
                                   "chance_test": {"target_accuracy": 5.0, "dest_accuracy": 25.0, "both_accuracy": 1.0}})
    assert "test references (human instructions)" in table.index
    assert not any("ceiling" in name for name in table.index)

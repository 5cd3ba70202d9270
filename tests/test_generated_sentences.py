"""Every generated sentence says only what its records hold: its numbers, its comparisons ("is above" where the
numbers are above) and its verdict words, which must be the claims table's own (crt_core.report.tables.claims VERDICTS,
in the form claims.verdict_phrase writes; crt_core.report.prose.sentence_check.wrong_verdicts).

Checked three ways: notebook 04's and 06's generators rendered from hand-made records, with a planted wrong
number, a flipped comparison and a flipped verdict each caught; the same generators rendered from the committed
records (results/runs, paper_tables/default/claims.md); and the committed executed copies
(results/notebooks/*.ipynb) and the README's generated blocks as they stand. The executed copies come from an
older commit: the wrong sentences they still hold, fixed at their source since, are listed in KNOWN_STALE, and
the test that they are clean is an xfail until the next clean rerun regenerates them."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest

from crt_core.report.tables.claims import ClaimRow
from crt_core.report.prose.sentence_check import numbers_in, unsupported_numbers, wrong_comparisons, wrong_verdicts
from tests.hand_made_records import ablation_runs

REPO = Path(__file__).resolve().parents[1]
RUNS = REPO / "results" / "runs"
CLAIMS_MD = REPO / "paper_tables" / "default" / "claims.md"
EXECUTED = REPO / "results" / "notebooks"
STALE_COMMIT = "e801b19"          # the commit the committed executed copies were made at
# (notebook, the wrong words) the executed copies of STALE_COMMIT still print; each is fixed at its source:
KNOWN_STALE = {
    # 04: a verdict made from the means; crt_core.report.prose.ablation_takeaways now says the claims rows' verdicts
    ("04_ablations.ipynb", "does not hold"),
    # 07: reranking's verdict from per-seed intervals, where the claims row "CRT + listener reranking above CRT"
    # says holds; crt_core.report.prose.takeaways.rerank_takeaways now states that row with claims.verdict_phrase
    ("07_augmentation.ipynb", "not shown to differ from"),
}


# ---- hand-made records --------------------------------------------------------------------------------------------
def _ablation_runs() -> pd.DataFrame:
    return ablation_runs(blind_dest_per_seed=24.0)


def _claims_rows() -> dict[tuple[str, str], ClaimRow]:
    rows = [ClaimRow("CRT (g) above (a)", "all streams best (Table III)", "CIDEr-D", 69.0, 77.6, 70.1, 84.0, "holds"),
            ClaimRow("CRT (g) above (f)", "all streams best (Table III); context helps", "CIDEr-D", 4.5, -3.4, -7.0,
                     0.2, "not shown"),
            ClaimRow("(f) above (c)", "destination helps", "CIDEr-D", 17.5, 8.2, 5.1, 11.9, "holds"),
            ClaimRow("CRT (g) above (f)", "the paper's thesis", "unique id. (look-alikes)", None, 1.7, -1.9, 5.2,
                     "not shown"),
            ClaimRow("[ours] CRT + all the variants above CRT (g)", "ours", "unique id. (look-alikes)", None, 31.6,
                     22.6, 40.0, "holds"),
            ClaimRow("[ours] CRT + all the variants (g) above (f)", "ours", "unique id. (look-alikes)", None, 21.3,
                     12.9, 29.8, "holds")]
    return {(r.claim, r.metric): r for r in rows}


def _lookalike_runs() -> pd.DataFrame:
    base = {"unique_id_share": 5.8, "spatial_share_lookalike": 0.0, "spatial_share_other": 0.1, "probe_lookalike": 50.4,
            "probe_category": 91.0, "direction_prefers_true": 54.4, "sampled_spatial_share_lookalike": 28.2,
            "sampled_spatial_share_other": 28.6, "sampled_unique_id_any": 23.4, "CIDEr-D": 97.7, "best_epoch": 3.96,
            "unique_id_reference_share": 71.0}
    rows = [{"run_id": "t_crt_g_s0", "method": "crt", "condition": "g", **base},
            {"run_id": "t_crt_f_s0", "method": "crt", "condition": "f", **base, "unique_id_share": 4.1},
            {"run_id": "t_crt+scst_g_s0", "method": "crt+scst", "condition": "g", **base, "unique_id_share": 1.4,
             "CIDEr-D": 98.1},
            {"run_id": "t_crt-best_g_s0", "method": "crt-best", "condition": "g", **base, "unique_id_share": 37.5,
             "spatial_share_lookalike": 64.6, "spatial_share_other": 14.5, "best_epoch": 7.88},
            {"run_id": "t_crt-best_f_s0", "method": "crt-best", "condition": "f", **base, "unique_id_share": 16.2,
             "spatial_share_lookalike": 30.2, "spatial_share_other": 12.5, "best_epoch": 9.13}]
    return pd.DataFrame(rows)


def _rendered_by_hand():
    """(name, sentences, records, derived) of each of notebook 04's and 06's generators on hand-made records."""
    from crt_core.config import ABLATIONS
    from crt_core.experiments.results import aggregate
    from crt_core.experiments.run_diagnostics import SAMPLES_PER_OBJECT
    from crt_core.report.prose.ablation_takeaways import ablation_takeaways
    from crt_core.report.prose.lookalike_story import checker_credits, lookalike_story

    runs = _ablation_runs()
    agg = aggregate(runs, ("CIDEr-D", "dest_accuracy"), by=("condition",))
    blind = runs[~runs["condition"].map(lambda c: "destination" in ABLATIONS[c])]
    seen = runs[runs["condition"].map(lambda c: "destination" in ABLATIONS[c])]
    dest = [seen["dest_accuracy"].mean(), blind["dest_accuracy"].mean(), blind["dest_coverage"].mean(),
            100 * blind["dest_accuracy"].sum() / blind["dest_coverage"].sum(), (blind["dest_coverage"] == 0).sum(),
            len(blind)]
    claims = _claims_rows()
    out = [("ablations", ablation_takeaways(agg, ABLATIONS, runs=runs, claims=claims).sentences,
            [agg, runs, [(r.ours, r.low, r.high) for r in claims.values()]], dest)]
    looks = _lookalike_runs()
    out.append(("look-alike story", lookalike_story(looks, claims, {"crt-best": [8.0], "crt": [4.0]}).sentences,
                [looks, [(r.ours, r.low, r.high) for r in claims.values()]], [8, 4, 2, 50, 5, SAMPLES_PER_OBJECT]))
    credited = {"identified": 4, "size": 4, "pattern": 0, "shine": 0, "spatial": 0, "lookalikes": 97}
    out.append(("checker credits", checker_credits(looks, credited, 0)[1:], [looks, credited], []))
    return out


def test_hand_made_records_render_sentences_that_hold():
    claims = _claims_rows()
    for name, sentences, records, derived in _rendered_by_hand():
        assert sentences, name
        for s in sentences:
            assert unsupported_numbers(s, *records, derived=derived) == [], f"{name}: {s!r}"
            assert wrong_comparisons(s) == [], f"{name}: {s!r}"
            assert wrong_verdicts(s, claims) == [], f"{name}: {s!r}"


def test_a_planted_number_a_flipped_comparison_or_a_flipped_verdict_is_caught():
    claims = _claims_rows()
    caught = {"number": 0, "comparison": 0, "verdict": 0}
    for name, sentences, records, derived in _rendered_by_hand():
        for s in sentences:
            token = next((t for t in numbers_in(s) if t not in ("0", "1", "95%", "25%", "33.3%", "50")), None)
            if token is not None:
                body = token.rstrip("%").replace(",", "")
                digits = len(body.split(".")[1]) if "." in body else 0
                planted = s.replace(token, f"{float(body) + 317.3:.{digits}f}" + "%" * token.endswith("%"), 1)
                assert unsupported_numbers(planted, *records, derived=derived), f"{name}: {planted!r}"
                caught["number"] += 1
            for right, wrong in (("is above", "is below"), ("is below", "is above"), ("cuts", "raises")):
                if right in s:
                    assert wrong_comparisons(s.replace(right, wrong, 1)), f"{name}: flipped {right!r} in {s!r}"
                    caught["comparison"] += 1
            for right, wrong in ((": holds (", ": not shown ("), (": not shown (", ": holds (")):
                if right in s:
                    assert wrong_verdicts(s.replace(right, wrong, 1), claims), f"{name}: flipped verdict in {s!r}"
                    caught["verdict"] += 1
    assert caught["number"] >= 10 and caught["comparison"] >= 2 and caught["verdict"] >= 4, caught
    assert wrong_verdicts("So on this run the paper's finding does not hold on CIDEr-D.", claims)
    assert wrong_verdicts("CRT (g) above (f) on CIDEr-D: not shown (ours -3.4, 95% CI [-7.0, +2.2])", claims)
    assert wrong_verdicts("Contradicted: CRT (g) above (f) on CIDEr-D.", claims)


def test_the_destination_sentence_splits_chance_from_silence():
    """Without x_dest a sentence that names no bin scores 0: the sentence says how often a bin is named and how
    often a named bin is right, so a mean below chance is explained, not called chance."""
    from crt_core.config import ABLATIONS
    from crt_core.report.prose.ablation_takeaways import destination_sentences

    sentences, numbers = destination_sentences(_ablation_runs(), ABLATIONS)
    assert "reach 12.0%, which is below chance" in sentences[0]
    assert "name a bin in 50.0% of cases (3 of the 6 runs name none at all)" in sentences[1]
    assert "24.0% name the requested bin, which is between the chance levels" in sentences[1]
    assert numbers["silent"] == 3


# ---- the committed records ----------------------------------------------------------------------------------------
def _committed():
    from crt_core.experiments.results import load_results
    from crt_core.report.tables.claims_record import read_claims_markdown

    if not CLAIMS_MD.is_file() or not RUNS.is_dir():
        pytest.skip("no committed default records")
    df = load_results(RUNS, "default")
    if df.empty:
        pytest.skip("no committed default runs")
    return df, read_claims_markdown(CLAIMS_MD)


def test_the_committed_records_render_sentences_that_hold():
    from crt_core.config import ABLATIONS
    from crt_core.evaluation.metrics import METRIC_KEYS
    from crt_core.experiments.results import aggregate
    from crt_core.experiments.run_diagnostics import SAMPLES_PER_OBJECT
    from crt_core.report.prose.ablation_takeaways import ablation_takeaways, destination_sentences
    from crt_core.report.prose.lookalike_story import checker_credits, epoch_caps, lookalike_story

    df, claims = _committed()
    crt = df[df["method"] == "crt"]
    agg = aggregate(crt, METRIC_KEYS + ("dest_accuracy",), by=("condition",))
    interval = [(r.ours, r.low, r.high) for r in claims.values()]
    _, dest = destination_sentences(crt, ABLATIONS)
    caps = epoch_caps(RUNS, df)
    means = df.groupby(["method", "condition"]).mean(numeric_only=True)     # the seed means the sentences state
    rendered = [("ablations", ablation_takeaways(agg, ABLATIONS, runs=crt, claims=claims).sentences,
                 [agg, crt, interval], list(dest.values())),
                ("look-alike story", lookalike_story(df, claims, caps).sentences, [means, interval, caps],
                 [50, 5, SAMPLES_PER_OBJECT, caps["crt-best"][0] / caps["crt"][0],
                  df[(df["method"] == "crt-best") & (df["condition"] == "g")]["best_epoch"].mean(),
                  df[(df["method"] == "crt") & (df["condition"] == "g")]["best_epoch"].mean()]),
                ("checker credits", checker_credits(df)[1:], [means], [])]
    story = " ".join(rendered[1][1])
    assert "CRT (g) above (f) on unique id. (look-alikes): not shown" in story and "SCST" in story
    assert "cuts unique identification" in story and "epoch cap of 8 against 4" in story
    for name, sentences, records, derived in rendered:
        for s in sentences:
            assert unsupported_numbers(s, *records, derived=derived) == [], f"{name}: {s!r}"
            assert wrong_comparisons(s) == [], f"{name}: {s!r}"
            assert wrong_verdicts(s, claims) == [], f"{name}: {s!r}"
    text = " ".join(rendered[0][1])
    assert "CRT (g) above (f) on CIDEr-D: not shown" in text and "does not hold" not in text


def test_the_error_figure_says_who_labelled_and_why_se_is_zero():
    from crt_core.report.human.error_analysis import error_counts, labelled_by_words, read_sheet, zero_se_reason

    sheet_csv = REPO / "results" / "error_analysis" / "default_sheet.csv"
    if not sheet_csv.is_file():
        pytest.skip("no committed default error sheet")
    sheet = read_sheet(sheet_csv)
    counts = error_counts(sheet)
    assert labelled_by_words(counts) == "automatic"
    assert zero_se_reason(counts, list(sheet["generated"])).startswith(f"0: none of the {len(sheet)} sentences")
    spatial = list(sheet["generated"])
    spatial[0] = "pick up the red can next to the blue cup and put it into the top left box"
    assert zero_se_reason(counts, spatial) is None       # a spatial expression that is not false: no such reason


# ---- the committed executed copies and the README ----------------------------------------------------------------
def generated_texts(nb: dict) -> list[tuple[int, str]]:
    """(cell index, text) of every generated output of an executed notebook: Markdown displays (takeaways,
    captions, tables) and printed text."""
    out = []
    for i, cell in enumerate(nb["cells"]):
        for o in cell.get("outputs", []) if cell["cell_type"] == "code" else []:
            if o.get("output_type") == "stream":
                out.append((i, "".join(o.get("text", ""))))
            elif "text/markdown" in o.get("data", {}):
                out.append((i, "".join(o["data"]["text/markdown"])))
    return out


def readme_blocks() -> list[tuple[str, str]]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    return [(m.group(1), m.group(2)) for m in re.finditer(r"<!-- (\w+):begin -->(.*?)<!-- \1:end -->", text, re.S)]


def executed_findings() -> list[tuple[str, str]]:
    """(where, what) for every verdict word that differs from claims.md or lies outside its vocabulary and every
    comparison its own numbers contradict, in the executed copies and the README's generated blocks."""
    from crt_core.report.tables.claims_record import read_claims_markdown
    from crt_core.report.prose.sentence_check import OFF_VOCABULARY

    claims = read_claims_markdown(CLAIMS_MD)
    found = []
    for path in sorted(EXECUTED.glob("[0-9][0-9]_*.ipynb")):
        for i, text in generated_texts(json.loads(path.read_text())):
            found += [(path.name, OFF_VOCABULARY.search(w).group(0) if OFF_VOCABULARY.search(w) else w)
                      for w in wrong_verdicts(text, claims) + wrong_comparisons(text)]
    for name, text in readme_blocks():
        found += [(f"README.md ({name})", w) for w in wrong_verdicts(text, claims) + wrong_comparisons(text)]
    return found


def _executed_commit() -> str | None:
    first = json.loads((EXECUTED / "04_ablations.ipynb").read_text())["cells"][0]
    m = re.search(r"commit (\w+)\)", "".join(first["source"]))
    return m.group(1) if m else None


def test_the_executed_copies_hold_no_wrong_sentence_beyond_the_known_stale_ones():
    """Each finding is one of KNOWN_STALE (fixed at its source since); on the copies of STALE_COMMIT, exactly
    those are found, so the check does see them."""
    if not CLAIMS_MD.is_file() or not EXECUTED.is_dir():
        pytest.skip("no committed executed copies")
    found = set(executed_findings())
    assert found <= KNOWN_STALE, sorted(found - KNOWN_STALE)
    if _executed_commit() == STALE_COMMIT:
        assert found == KNOWN_STALE


@pytest.mark.xfail(strict=True, reason=f"the committed executed copies are from commit {STALE_COMMIT}: 04 still "
                   "says 'does not hold' (a verdict made from the means) and 07 'not shown to differ from' where "
                   "claims.md says holds; the next clean rerun regenerates them (then remove this mark)")
def test_the_executed_copies_hold_no_wrong_sentence():
    assert executed_findings() == []


def test_the_executed_copies_numbers_of_04_and_06_are_the_records():
    """The takeaway and caption sentences of the executed 04 and 06 state only numbers of the committed records
    (every run's metrics, the tables, the error sheet), and a planted wrong number in one is caught."""
    from crt_core.report.prose.sentence_check import record_values

    if not EXECUTED.is_dir():
        pytest.skip("no committed executed copies")
    records = [json.loads(p.read_text()) for p in RUNS.glob("default_*/**/*.json") if "curves" not in p.parts]
    tables = [float(t[0].replace(",", "") + t[1]) for p in (REPO / "paper_tables" / "default").glob("*.md")
              for t in re.findall(r"(?<![\w.])(\d{1,3}(?:,\d{3})+|\d+)(\.\d+)?", p.read_text())]
    sheet = pd.read_csv(REPO / "results" / "error_analysis" / "default_sheet.csv")
    values = record_values(*records, tables, sheet.select_dtypes("number"))
    lines = [ln[2:] for name in ("04_ablations.ipynb", "06_error_analysis_and_mos.ipynb")
             for _, text in generated_texts(json.loads((EXECUTED / name).read_text()))
             if text.startswith("### ") for ln in text.splitlines() if ln.startswith("- ")]
    assert len(lines) >= 8
    for line in lines:
        assert unsupported_numbers(line, values) == [], line
    planted = next(ln for ln in lines if "98.9" in ln).replace("98.9", "415.2", 1)
    assert unsupported_numbers(planted, values) == ["415.2"]


def test_the_readme_claims_block_agrees_with_claims_md_and_a_flipped_verdict_is_caught():
    from crt_core.report.tables.claims_record import read_claims_markdown

    if not CLAIMS_MD.is_file():
        pytest.skip("no committed claims table")
    claims = read_claims_markdown(CLAIMS_MD)
    blocks = dict(readme_blocks())
    text = blocks.get("results", "")
    assert wrong_verdicts(text, claims) == []
    contradicted = [k for k, r in claims.items() if r.verdict == "contradicted"]
    if "Contradicted: " in text and contradicted:
        assert wrong_verdicts(text.replace("Contradicted: ", "Not shown: ", 1), claims)
    planted = CLAIMS_MD.read_text(encoding="utf-8").replace("**not shown**", "**holds**", 1)
    assert wrong_verdicts(planted, claims)


def test_the_story_states_the_thesis_on_the_variant_from_its_claims_row_and_its_f_runs():
    """With variant best's (f) runs and its claims row, the look-alike story says what removing the context stream
    does to the variant, in the claims row's own verdict form; without the (f) runs it says nothing of it."""
    from crt_core.report.prose.lookalike_story import VARIANT_THESIS, lookalike_story

    looks, claims, caps = _lookalike_runs(), _claims_rows(), {"crt-best": [8.0], "crt": [4.0]}
    story = " ".join(lookalike_story(looks, claims, caps).sentences)
    assert ("its (f) runs single out 16.2%): [ours] CRT + all the variants (g) above (f) on unique id. "
            "(look-alikes): holds (ours +21.3, 95% CI [+12.9, +29.8])") in story
    without_f = looks[~((looks["method"] == "crt-best") & (looks["condition"] == "f"))]
    assert VARIANT_THESIS in story and VARIANT_THESIS not in " ".join(lookalike_story(without_f, claims, caps).sentences)

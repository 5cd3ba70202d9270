"""Paper tables from a fake results folder: bold placement, n/a and missing cells, provenance, LaTeX syntax."""
import json
import re
from pathlib import Path

import pytest

from crt_core.config import get_profile
from crt_core.report.tables.provenance import PROVENANCE_KEYS, collect_provenance
from crt_core.report.tables.tables import build_tables, to_latex, to_markdown, write_all_tables

FIXTURE = Path(__file__).parent / "fixtures" / "mos"

# CIDEr-D per (method, condition): CRT best among ours; ORT best ROUGE-L (to check bold is per column).
FAKE = {("sat", "g"): (10.0, 30.0), ("aben", "g"): (12.0, 35.0), ("ort", "g"): (20.0, 50.0),
        ("crt", "g"): (60.0, 45.0), ("crt", "a"): (15.0, 33.0)}


def _write_run(root: Path, method: str, cond: str, seed: int, cider: float, rouge: float) -> None:
    d = root / f"fake_{method}_{cond}_s{seed}"
    d.mkdir(parents=True)
    prof = get_profile("smoke").to_dict()
    prof["name"] = "fake"
    (d / "run.json").write_text(json.dumps({"profile": "fake", "method": method, "condition": cond,
                                            "seed": seed, "streams": []}))
    (d / "config.json").write_text(json.dumps({
        "method": method, "profile": prof, "schedule": {"name": "constant"},
        "data_provenance": {"manifest_counts": {"train": {"images": 9, "objects": 90, "instructions": 250},
                                                "test": {"images": 2, "objects": 20, "instructions": 55}},
                            "features": {"backbone": "efficientnet_lite0", "weights": "/x/lite0.pth",
                                         "weights_sha256": "ab" * 32, "pretrained": True, "random": False}}}))
    (d / "metrics.json").write_text(json.dumps({
        "BLEU4": 5.0 + seed, "ROUGE-L": rouge + seed, "METEOR": 10.0 + seed, "CIDEr-D": cider + 2 * seed,
        "SPICE": None, "spice_status": "SPICE unavailable: stanford-corenlp-3.6.0.jar not found in lib",
        "selection_metric": "CIDEr-D", "dest_accuracy": 50.0 + seed,
        "train_summary": {"parameters": 1_234_567}}))


@pytest.fixture()
def results(tmp_path) -> Path:
    root = tmp_path / "results" / "runs"
    for (m, c), (cider, rouge) in FAKE.items():
        for seed in (0, 1):
            _write_run(root, m, c, seed, cider, rouge)
    return root


def _tables(results):
    return {t.key: t for t in build_tables(results, "fake")}


def _row(table, *first):
    return next(r for r in table.rows if [c.text for c in r[:len(first)]] == list(first))


def test_table2_bold_and_na(results):
    t = _tables(results)["table2_methods"]
    col = {h: i for i, h in enumerate(t.header)}
    crt, ort, aben = _row(t, "CRT", "ours"), _row(t, "ORT ‡", "ours"), _row(t, "ABEN", "ours")   # ‡: no target
    assert crt[col["CIDEr-D"]].text == "61.0 ± 1.4" and crt[col["CIDEr-D"]].bold
    assert not ort[col["CIDEr-D"]].bold and ort[col["ROUGE-L"]].bold and not crt[col["ROUGE-L"]].bold
    # ties over all ours rows: no best, nothing bold
    assert not any(_row(t, m, "ours")[col["BLEU4"]].bold for m in ("SAT ‡", "ABEN", "ORT ‡", "CRT"))
    # paper rows bold separately: CRT's CIDEr-D, ABEN's BLEU4
    assert _row(t, "CRT", "paper")[col["CIDEr-D"]].bold and _row(t, "ABEN", "paper")[col["BLEU4"]].bold
    assert not _row(t, "CRT", "paper")[col["BLEU4"]].bold
    assert _row(t, "CRT", "paper")[col["CIDEr-D"]].text == "96.6 ± 12.0"
    # SPICE is null in every run: n/a with a reason, never a number
    assert aben[col["SPICE"]].text == "n/a (CoreNLP jars missing)"
    assert "[extra] dest. acc." in col and crt[col["[extra] dest. acc."]].text == "50.5 ± 0.7"
    assert _row(t, "CRT", "paper")[col["[extra] dest. acc."]].text == "—"


def test_table3_missing_rows_and_paper_cells(results):
    t = _tables(results)["table3_ablations"]
    col = {h: i for i, h in enumerate(t.header)}
    b = _row(t, "(b) ‡", "", "✓", "", "ours")
    assert all(b[col[m]].text == "missing" for m in ("BLEU4", "CIDEr-D", "SPICE"))
    assert _row(t, "(g)", "✓", "✓", "✓", "paper")[col["SPICE"]].text == "44.0 ± 2.3"
    assert _row(t, "(a)", "✓", "", "", "paper")[col["BLEU4"]].text == "7.1 ± 1.8"   # the paper's five metrics
    paper_rows = [r for r in t.rows if r[4].text == "paper"]
    assert len(paper_rows) == 7 and all(r[col[m]].value is not None for r in paper_rows
                                        for m in ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE"))
    assert any("Scoring unit: object" in n for n in t.notes)
    g, a = _row(t, "(g)", "✓", "✓", "✓", "ours"), _row(t, "(a) ‡", "✓", "", "", "ours")
    assert g[col["CIDEr-D"]].bold and not a[col["CIDEr-D"]].bold


def test_table1_describes_the_faithful_crt_not_a_variant(results):
    """A named variant's run (variant best: more epochs, more parameters) sorts before the faithful CRT (g)'s
    folder; Table I still reads the faithful run's epochs and parameters, and says which run it read."""
    from crt_core.report.tables.tables import table_parameters

    variant = results / "fake_crt-best_g_s0"
    _write_run(results, "crt-best", "g", 0, 70.0, 50.0)
    run = json.loads((variant / "run.json").read_text())
    (variant / "run.json").write_text(json.dumps(dict(run, method="crt", variant="best")))
    cfg = json.loads((variant / "config.json").read_text())
    (variant / "config.json").write_text(json.dumps(dict(cfg, method="crt", epochs=8)))
    (variant / "metrics.json").write_text(json.dumps({"CIDEr-D": 70.0, "train_summary": {"parameters": 1_754_946}}))
    for seed in (0, 1):
        faithful = results / f"fake_crt_g_s{seed}" / "config.json"
        faithful.write_text(json.dumps(dict(json.loads(faithful.read_text()), epochs=4)))
    t1 = table_parameters(results, "fake", {})
    ours = t1.frame().set_index("parameter")["ours"]
    assert ours["epochs (CRT)"] == "4" and ours["trainable parameters (CRT)"] == "1,234,567 (1.23M)"
    assert t1.notes[0].startswith("Ours: from fake_crt_g_s0/config.json (the faithful CRT (g)")


def test_table1_mos_and_errors(results, tmp_path):
    tabs = _tables(results)
    t1 = tabs["table1_parameters"].frame().set_index("parameter")
    assert t1.loc["learning rate", "paper"] == "5e-4" and t1.loc["d_model", "ours"] == "32"
    assert t1.loc["trainable parameters (CRT)", "ours"] == "1,234,567 (1.23M)"
    mos = tabs["table_mos"].frame()
    assert (mos["ours MOS"] == "not collected").all()
    assert list(tabs["table_errors"].frame()["ours"]) == ["missing"] * 7      # 5 categories, errors, samples
    # with the fixture ratings the MOS table has numbers and says which test
    t = {t.key: t for t in build_tables(results, "fake", mos_ratings=FIXTURE / "ratings.csv",
                                        mos_key=FIXTURE / "key.csv", claims=False)}["table_mos"]
    f = t.frame().set_index("system")
    assert f.loc["CRT", "ours MOS"] == "2.7 ± 1.0" and f.loc["reference", "ratings"] == "6"
    assert t.rows[0][2].bold and not t.rows[2][2].bold
    assert any("Wilcoxon" in n for n in t.notes)


def test_provenance_footer(results):
    prov = collect_provenance("fake", results)
    assert set(PROVENANCE_KEYS) <= set(prov)
    assert prov["seeds"] == [0, 1] and prov["backbone"] == "efficientnet_lite0" and prov["runs"] == 10
    assert "synthetic" in prov["data source"] and "train 9 img" in prov["data counts"]
    assert "pretrained" in prov["weights"] and "abababab" in prov["weights"]
    md = to_markdown(_tables(results)["table2_methods"])
    for key in PROVENANCE_KEYS:
        assert f"- {key}: " in md
    unfinished = results / "fake_crt_b_s0"
    unfinished.mkdir()
    (unfinished / "run.json").write_text(json.dumps({"profile": "fake", "method": "crt", "condition": "b",
                                                     "seed": 7}))
    assert collect_provenance("fake", results)["seeds"] == [0, 1]     # an unfinished run is not counted
    empty = collect_provenance("nothing", results)
    assert empty["backbone"] == "missing (no runs)" and empty["seeds"] == []


def _balanced(text: str) -> bool:
    depth = 0
    for m in re.finditer(r"(?<!\\)[{}]", text):
        depth += 1 if m.group() == "{" else -1
        if depth < 0:
            return False
    return depth == 0


def test_latex_is_syntactically_sound(results, tmp_path):
    written = write_all_tables(results, tmp_path / "paper_tables", "fake")
    assert len(written) == 20 and all(p.parent.name == "fake" for p in written)   # 10 tables; no README for "fake"
    for path in written:
        text = path.read_text()
        assert "nan" not in text.lower().replace("nanc", "")      # never a NaN printed as a number
        if path.suffix != ".tex":
            continue
        assert _balanced(text), path
        assert text.count(r"\begin{") == text.count(r"\end{")
        code = "\n".join(line for line in text.splitlines() if not line.startswith("%"))
        assert not re.search(r"(?<!\\)[_%&#]", code.replace(" & ", " ").replace(r"\\", "")), path
        body = text[text.index(r"\begin{tabular}"):text.index(r"\end{tabular}")]
        n_cols = len(re.search(r"\\begin\{tabular\}\{(l+)\}", body).group(1))
        for line in body.splitlines()[2:]:
            if line.endswith(r"\\"):
                assert line.count(" & ") == n_cols - 1, line


def test_no_runs_means_missing_everywhere(tmp_path):
    tabs = {t.key: t for t in build_tables(tmp_path / "runs", "smoke")}
    ours = [r for r in tabs["table2_methods"].rows if r[1].text == "ours"]
    assert {r[2].text for r in ours} == {"object", "instruction"}          # every table says its unit
    assert all(c.text == "missing" for r in ours for c in r[3:])
    assert "No finished run" in tabs["table1_parameters"].notes[0]
    assert to_latex(tabs["table2_methods"]).count(r"\textbf{") >= 5     # paper bests + Provenance label


def test_the_run_count_says_what_the_runs_are_and_why_the_footer_differs():
    import pandas as pd

    from crt_core.report.prose.sentence_check import unsupported_numbers
    from crt_core.report.tables.tables import run_counts_text

    runs = pd.DataFrame({"run_id": ["p_crt_g_s0", "p_sat_g_s0", "p_crt-best_g_s0", "p_crt_g_s0/scst"],
                         "method": ["crt", "sat", "crt-best", "crt+scst"]})
    text = run_counts_text(runs, ["p_crt_g_s0", "p_sat_g_s0", "p_ort_g_s0"], 3, "p")
    assert text.startswith("4 finished runs of profile 'p': 2 of the grid's 3 (Tables II and III; 1 missing")
    assert "1 of the named CRT variants" in text and "1 SCST fine-tuning (" in text
    assert "'runs: 3': it counts run folders, 3 here, and not the fine-tunings inside them." in text
    assert unsupported_numbers(text, [4, 2, 3, 1]) == []
    assert "against 3 run folders" in run_counts_text(runs, ["p_crt_g_s0"], 5, "p")


def test_the_reranking_note_explains_a_destination_the_speaker_never_had():
    import pandas as pd

    from crt_core.report.prose.sentence_check import unsupported_numbers, wrong_comparisons
    from crt_core.report.tables.tables_methods import rerank_destination_text

    rerank = pd.DataFrame({"method": ["aben", "aben", "crt", "crt"], "condition": "g",
                           "plain_dest_accuracy": [22.0, 25.0, 100.0, 100.0], "dest_accuracy": [99.0, 98.0, 100.0, 100.0]})
    text = rerank_destination_text(rerank)
    assert "reranking raises ABEN's from 23.5 to 98.5; CRT's stays at 100.0" in text
    assert "ABEN is never given the destination (Table II), so that destination comes from the listener" in text
    means = [23.5, 98.5, 100.0]
    assert unsupported_numbers(text, means) == [] and wrong_comparisons(text) == []
    assert wrong_comparisons(text.replace("from 23.5 to 98.5", "from 98.5 to 23.5"))        # a flipped change
    assert rerank_destination_text(rerank.drop(columns="plain_dest_accuracy")) is None

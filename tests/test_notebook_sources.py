"""notebooks/ holds sources without outputs, each linking its executed copy, all taking the same parameters;
papermill's ``-p data_root`` is honoured (two notebooks run on a copy of the smoke data). Every cell has an id,
every module a notebook names exists, no notebook or README line types a result or a paper value, and every
number and comparison of a generated sentence (takeaways, README blocks) comes from the record it summarises
(crt_core.report.prose.sentence_check), with a planted wrong number caught."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("[0-9][0-9]_*.ipynb"))
PARAMETERS = ("profile", "data_root", "seeds", "device")


def _cells(path: Path) -> list[dict]:
    return json.loads(path.read_text())["cells"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_source_has_no_outputs_and_links_its_executed_copy(path):
    nb = json.loads(path.read_text())
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: code cells {dirty} carry outputs or execution counts (strip them)"
    assert "widgets" not in nb.get("metadata", {}), f"{path.name}: widget state saved"
    assert f"results/notebooks/{path.name}" in "".join(nb["cells"][0]["source"]), \
        f"{path.name}: the first cell must link its executed copy"
    assert not any("NBVAL_CHECK_OUTPUT" in "".join(c["source"]) for c in nb["cells"]), \
        f"{path.name}: NBVAL_CHECK_OUTPUT needs stored outputs; assert in the cell instead"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_takes_the_same_parameters(path):
    params = [c for c in _cells(path) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(params) == 1, f"{path.name}: one papermill parameters cell"
    names = {line.split("=")[0].strip() for line in "".join(params[0]["source"]).splitlines() if "=" in line}
    assert set(PARAMETERS) <= names, f"{path.name}: parameters {sorted(set(PARAMETERS) - names)} missing"
    rest = "".join("".join(c["source"]) for c in _cells(path) if c["cell_type"] == "code")
    assert "notebook_profile(profile, data_root=data_root, seeds=seeds, device=device" in rest, \
        f"{path.name}: the parameters must reach the profile (crt_core.experiments.notebook_params.notebook_profile)"


def test_notebook_profile_applies_the_parameters(tmp_path):
    from crt_core.experiments.notebook_params import notebook_profile

    cfg, overrides = notebook_profile("smoke", data_root=str(tmp_path), seeds=[3, 4], device="cpu")
    assert cfg.data.data_root == str(tmp_path) and tuple(cfg.seeds) == (3, 4) and cfg.train.device == "cpu"
    assert len(overrides) == 3
    default, none = notebook_profile("smoke")
    assert none == [] and default.data.data_root == "data/synthetic-smoke"
    with pytest.raises(ValueError):
        notebook_profile("smoke", seeds=[])


def test_papermill_honours_data_root(tmp_path):
    """Notebooks 01 and 02 under smoke with ``-p data_root`` set to a copy of the smoke data: each reports and
    uses that folder (its split manifest and feature cache appear there), not the profile's."""
    pm = pytest.importorskip("papermill")
    from crt_core.config import get_profile
    from crt_core.data.prepare import ensure_dataset
    from crt_core.paths import resolve

    src = resolve(ensure_dataset(get_profile("smoke").data, progress=False))
    copy = tmp_path / "my-smoke-copy"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("splits*", "features*", "*.pt", "*.npz"))
    for name in ("01_data_split.ipynb", "02_feature_extraction.ipynb"):
        out = tmp_path / name
        pm.execute_notebook(str(REPO / "notebooks" / name), str(out), parameters={"profile": "smoke",
                            "data_root": str(copy)}, kernel_name="python3", cwd=str(REPO / "notebooks"),
                            progress_bar=False, log_output=False)
        text = "".join("".join(o.get("text", "")) for c in _cells(out) for o in c.get("outputs", []))
        assert str(copy) in text, f"{name} did not report the data_root it was given"
        assert str(src) not in text, f"{name} still used the profile's folder"


def _code(name: str) -> str:
    return "".join("".join(c["source"]) for c in _cells(REPO / "notebooks" / name) if c["cell_type"] == "code")


def test_each_notebook_does_its_own_work_and_the_tables_run_last():
    """The error sheet is made in the error-analysis notebook, the listener trained in the augmentation notebook
    that uses it, both before the tables notebook, which runs last and only reads results (issue 12, item 8)."""
    names = [p.name for p in NOTEBOOKS]
    assert names[-1] == "08_paper_tables.ipynb", names
    order = {n.split("_", 1)[1]: k for k, n in enumerate(names)}
    assert order["error_analysis_and_mos.ipynb"] < order["augmentation.ipynb"] < order["paper_tables.ipynb"]
    assert "make_error_sheet(" in _code("06_error_analysis_and_mos.ipynb")
    assert "load_or_train_listener(" in _code("07_augmentation.ipynb") and "listener_table(" in _code("07_augmentation.ipynb")
    tables = _code("08_paper_tables.ipynb")
    hidden = [f for f in ("make_error_sheet", "make_mos_sheet", "listener_table", "load_or_train_listener",
                          "train_listener", "ensure_runs(") if f in tables]
    assert not hidden, f"08_paper_tables trains or labels: {hidden}"
    others = [n for n in names[:-1] if "write_all_tables" in _code(n)]
    assert not others, f"only the tables notebook writes paper_tables/: {others}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_functions_that_read_the_data_get_the_profile_with_its_parameters(path):
    """``-p data_root``/``seeds`` reach every function that loads the dataset: they are given the Profile that
    ``notebook_profile`` returned, not the profile's name (which would reload the profile's own folder)."""
    import re

    code = "".join("".join(c["source"]) for c in _cells(path) if c["cell_type"] == "code")
    bare = re.findall(r"\b(make_error_sheet|make_mos_sheet|prepare_run_data|run_grid)\(profile\b", code)
    assert not bare, f"{path.name}: {sorted(set(bare))} get the profile name instead of the Profile"


# ---- issue 28: every cell has an id, every module named exists, no typed value, every sentence from its record --

@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_cell_has_its_own_id_and_the_source_note(path):
    """nbformat warns on a cell without an id (it will become an error); the main job rewrites the first cell's
    source note into an executed copy's note (crt_core.jobs.reproduce.mark_executed_copy), so it must be there."""
    import warnings

    import nbformat

    from crt_core.jobs.reproduce import SOURCE_NOTE

    ids = [c.get("id") for c in _cells(path)]
    assert all(ids) and len(set(ids)) == len(ids), f"{path.name}: cells without an id or with a repeated one: {ids}"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nbformat.validate(nbformat.read(path, as_version=4))
    first = "".join(_cells(path)[0]["source"]).splitlines()
    assert sum(line.startswith(SOURCE_NOTE) for line in first) == 1, f"{path.name}: cell 0 lacks {SOURCE_NOTE!r}"


MODULE_PATH = re.compile(r"\bcrt_core/[\w/]+\.py\b")
DOTTED = re.compile(r"\bcrt_core(?:\.\w+)+")


def _named_objects(text: str) -> list[str]:
    return MODULE_PATH.findall(text) + DOTTED.findall(text)


def _exists(name: str) -> bool:
    """A file path under the repository, or a dotted module (and attributes of it) that imports."""
    import importlib

    if name.endswith(".py") and "/" in name:
        return (REPO / name).is_file()
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_module_a_notebook_names_exists(path):
    """A module path or dotted name in a notebook's prose or code (``crt_core/report/figures/attention_viz.py``,
    ``crt_core.report.teaching.primers.model_anatomy``) must exist, so a reader who follows it finds the code."""
    text = "\n".join("".join(c["source"]) for c in _cells(path))
    missing = sorted({n for n in _named_objects(text) if not _exists(n)})
    assert not missing, f"{path.name} names modules that do not exist: {missing}"


def test_the_module_check_catches_a_moved_module():
    assert _named_objects("see `crt_core/attention_viz.py` and crt_core.report.teaching.primers.model_anatomy") == \
        ["crt_core/attention_viz.py", "crt_core.report.teaching.primers.model_anatomy"]
    assert not _exists("crt_core/attention_viz.py") and _exists("crt_core/report/figures/attention_viz.py")
    assert _exists("crt_core.report.teaching.primers.model_anatomy") and not _exists("crt_core.report.teaching.primers.no_such_thing")
    assert not _exists("crt_core.attention_viz")


def _paper_values() -> set[str]:
    """How the paper's numbers would look when typed: Tables II-III as "mean" (from 10 up, so that a λ of 8.0 is
    not mistaken for one) and "mean ± std", the MOS, its p-value, the error counts and the parameter count."""
    from crt_core.report.tables import paper_numbers as pn

    values = {pn.PAPER_TABLE_I["trainable parameters (CRT)"], f"{pn.PAPER_MOS_P:.1e}",
              f"{pn.PAPER_ERROR_TOTALS['errors']} errors"}
    for table in (pn.PAPER_TABLE_II, pn.PAPER_TABLE_III):
        for row in table.values():
            for mean, std in row.values():
                values.add(f"{mean:.1f} ± {std:.1f}")
                if mean >= 10:
                    values.add(f"{mean:.1f}")
    names = {"reference": "reference", "aben": "ABEN", "crt": "CRT"}
    values |= {f"{names[k]} {m}" for k, (m, _) in pn.PAPER_MOS.items()} | {f"{m} ± {s}" for m, s in pn.PAPER_MOS.values()}
    values |= {f"{k} {n}" for k, n in pn.PAPER_ERRORS.items()}
    return values


def _result_values() -> set[str]:
    """The committed default runs' headline results as they would be typed (one decimal, from 10 up): per run and
    per method and condition's mean."""
    from crt_core.experiments.results import aggregate, load_results

    df = load_results(REPO / "results" / "runs", "default")
    cols = tuple(c for c in ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "dest_accuracy", "unique_id_share")
                 if c in df.columns)
    if not len(df):
        return set()
    agg = aggregate(df, cols, by=("method", "condition"))
    values = [x for c in cols for x in df[c].dropna()] + [x for c in cols for x in agg[f"{c} mean"].dropna()]
    return {f"{x:.1f}" for x in values if x >= 10}


def _hand_written_lines() -> dict[str, list[str]]:
    """Every notebook source line, and the README's lines outside its generated blocks (<!-- x:begin --> ...)."""
    out = {p.name: [line for c in _cells(p) for line in "".join(c["source"]).splitlines()] for p in NOTEBOOKS}
    readme = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", "", (REPO / "README.md").read_text(encoding="utf-8"),
                    flags=re.S)
    out["README.md"] = readme.splitlines()
    return out


def test_no_notebook_or_readme_line_types_a_result_or_a_paper_value():
    """Results are printed by code from the records and paper values come from crt_core.report.tables.paper_numbers;
    a hand-written line with one of them goes stale the moment a rerun or a correction changes it."""
    from crt_core.report.prose.sentence_check import typed_values

    paper, results = _paper_values(), _result_values()
    found = [f"{name}:{k}: {'paper' if v in paper else 'result'} value {v!r} in {line.strip()[:100]!r}"
             for name, lines in _hand_written_lines().items() for k, v, line in typed_values(lines, paper | results)]
    assert not found, "\n".join(found)
    planted = ["The paper's CRT reaches CIDEr-D 96.6 on the test split.", "The paper found 43 errors."]
    assert [v for _, v, _ in typed_values(planted, paper)] == ["96.6", "43 errors"]
    assert typed_values(["a λ grid of 0.5, 1.0 and 8.0", "196.61 and 96.65 are other numbers"], paper) == []


# ---- generated sentences: every number from the record, every comparison true -----------------------------------

def _runs_frame():
    import pandas as pd

    rows = []
    for method, base, distinct in (("crt", 90.0, 390), ("ort", 25.0, 1), ("sat", 19.0, 2), ("aben", 87.0, 300)):
        for seed in (0, 1):
            rows.append({"run_id": f"t_{method}_g_s{seed}", "method": method, "condition": "g", "seed": seed,
                         "CIDEr-D": base + 1.3 * seed, "BLEU4": base / 3 + seed, "dest_accuracy": 100.0 if method == "crt"
                         else 22.0 + seed, "distinct_sentences": distinct + seed, "test_images": 20, "test_objects": 481,
                         "best_epoch": 0.375 + seed, "input_independent": distinct < 5})
    return pd.DataFrame(rows)


def _ablation_frame():
    from tests.hand_made_records import ablation_runs

    return ablation_runs(blind_dest_per_seed=18.0)


def _rerank_frame(cis):
    import pandas as pd

    return pd.DataFrame([{"run_id": f"t_{m}_g_s{s}", "gain_ci95": ci, "plain_unique_id": 2.06 + s,
                          "unique_id_share": 4.12 + s, "plain_dest_accuracy": 21.4 + s if m == "aben" else 100.0,
                          "dest_accuracy": 96.9 - s if m == "aben" else 100.0, "plain_BLEU4": 25.2 - s,
                          "BLEU4": 34.2 - s, "CIDEr-D": 95.6 + s, "slowdown": 3.1 - 0.2 * s,
                          "sentences_per_s": 6.5 + s, "plain_sentences_per_s": 20.5 + s}
                         for m in ("crt", "aben") for s, ci in enumerate(cis)])


def _rendered():
    """(name, sentences, records, derived) for each generated text checked below."""
    import numpy as np
    import pandas as pd

    from crt_core.config import ABLATIONS
    from crt_core.experiments.results import aggregate
    from crt_core.report.prose import ablation_takeaways as at
    from crt_core.report.prose import takeaways as tk
    from crt_core.report.figures.attention_viz import LOWEST, Pick
    from crt_core.report.prose.notebook_time import measured_time
    from crt_core.report.tables.paper_numbers import PAPER_TABLE_II

    out = []
    runs = _runs_frame()
    agg = aggregate(runs, ("CIDEr-D", "dest_accuracy"), by=("method",))
    out.append(("methods", tk.methods_takeaways(agg, "CIDEr-D", paper=PAPER_TABLE_II, runs=runs).sentences,
                [agg, runs, PAPER_TABLE_II["crt"]["CIDEr-D"]], []))
    abl = _ablation_frame()
    agg4 = aggregate(abl, ("CIDEr-D", "dest_accuracy"), by=("condition",))
    blind = abl[~abl["condition"].map(lambda c: "destination" in ABLATIONS[c])]
    seen = abl[abl["condition"].map(lambda c: "destination" in ABLATIONS[c])]
    dest = [seen["dest_accuracy"].mean(), blind["dest_accuracy"].mean(), blind["dest_coverage"].mean(),
            100 * blind["dest_accuracy"].sum() / blind["dest_coverage"].sum(), (blind["dest_coverage"] == 0).sum()]
    out.append(("ablations", at.ablation_takeaways(agg4, ABLATIONS, "CIDEr-D", runs=abl).sentences, [agg4, abl],
                [*dest, len(blind)]))
    out.append(("exercise", [at.change_answer(93.7, 97.1, "down"), at.change_answer(93.7, 90.0, "down")],
                [93.7, 97.1, 90.0], [97.1 - 93.7, 90.0 - 93.7]))
    summary = _rerank_frame([[0.0, 6.0], [-1.0, 3.1]])
    means = [summary[summary["run_id"].str.contains(f"_{m}_")].select_dtypes("number").mean()   # seed means
             for m in ("crt", "aben")]
    out.append(("rerank", tk.rerank_takeaways(summary).sentences, [summary, means], [len(summary) // 2]))
    out.append(("features", tk.features_takeaways(0.52, 0.358, True, 1280, 29, 0.0, first_hit=True).sentences,
                [0.52, 0.358, 1280, 29, 0.0], [0.52 / 0.358]))
    from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET
    from crt_core.report.prose.attention_reading import attention_takeaways
    from crt_core.report.figures.attention_viz import TokenAttention, region_labels

    roles = np.array([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * 28)
    by_token = [[0.04, 0.22], [0.73, 0.01], [0.0, 0.25], [0.03, 0.2]]          # (target, destination) per token
    weights = np.array([[t, d] + [(1 - t - d) / 28] * 28 for t, d in by_token])  # the context spread evenly
    attention = TokenAttention(["move", "tape", "left", "box"], weights, np.zeros((30, 4)), roles,
                               region_labels(roles), "move the tape to the left box")
    picks = [Pick("1.png#0", "success (no look-alike)", True, "", 500.0, "bl", "bl"),
             Pick("2.png#1", LOWEST, None, "", 2.7, "tr", "tr")]
    means = [weights.mean(axis=0), weights[[2, 3]].mean(axis=0)]              # all tokens, the bin words
    out.append(("attention", attention_takeaways(attention, picks).sentences,
                [weights.ravel().tolist(), [m.tolist() for m in means], [m[2:].sum() for m in means], len(picks),
                 1, 28], []))
    counts = pd.DataFrame([{"category": c, "count": n, "labelled by": "automatic"}
                           for c, n in (("STE", 39), ("MTE", 14), ("DE", 0), ("SE", 0), ("O", 4))])
    sheet = ["move the red can to the top left box", "put the cup in the bottom right box"]
    out.append(("errors", tk.error_takeaways(counts, 100, generated=sheet).sentences, [counts, 100, len(sheet)], []))
    timing = REPO / "results" / "notebooks" / "timing.json"
    record = json.loads(timing.read_text())
    seconds = record["notebooks"]["01_data_split.ipynb"]["seconds"]
    out.append(("measured time", [measured_time("01_data_split.ipynb", timing)], [record],
                [seconds // 60, seconds % 60]))        # "8 min 56 s"
    return out


def test_every_number_and_comparison_in_a_generated_sentence_comes_from_its_record():
    from crt_core.report.prose.sentence_check import unsupported_numbers, wrong_comparisons

    for name, sentences, records, derived in _rendered():
        for s in sentences:
            assert unsupported_numbers(s, *records, derived=derived) == [], f"{name}: {s!r}"
            assert wrong_comparisons(s) == [], f"{name}: {s!r}"


def test_the_sentence_check_catches_a_planted_wrong_number_or_comparison():
    """Render from a record, then alter one number, or the direction of one comparison: the check must fail."""
    from crt_core.report.prose.sentence_check import numbers_in, unsupported_numbers, wrong_comparisons

    caught = 0
    for name, sentences, records, derived in _rendered():
        for s in sentences:
            for token in numbers_in(s):
                if token in ("0", "1", "95%", "25%", "33.3%"):
                    continue
                body = token.rstrip("%").replace(",", "")
                wrong = f"{float(body) + 317.3:.{len(body.split('.')[1]) if '.' in body else 0}f}" + "%" * token.endswith("%")
                planted = s.replace(token, wrong, 1)
                assert unsupported_numbers(planted, *records, derived=derived), f"{name}: {planted!r} not caught"
                caught += 1
                break
            for right, wrong in (("is above", "is below"), ("is below", "is above"), ("raises", "lowers")):
                if right in s:
                    assert wrong_comparisons(s.replace(right, wrong, 1)), f"{name}: flipped {right!r} not caught"
                    caught += 1
    assert caught >= 10
    assert wrong_comparisons("CRT's CIDEr-D 93.7 is above (f)'s 97.1.") and \
        wrong_comparisons("reranking raises BLEU-4 from 34.5 to 34.1")


def test_the_reranking_takeaway_takes_its_verdict_from_the_claims_row_and_says_why_seeds_differ():
    """Per seed it only counts the intervals that exclude 0; the verdict is the claims row's (pooled over seeds),
    with the reason a pooled 'holds' can sit beside seeds that each show nothing; ABEN's reranked destination is
    said to come from the listener."""
    from crt_core.report.tables.claims import ClaimRow, VERDICTS
    from crt_core.report.prose.takeaways import RERANK_CLAIM, rerank_takeaways

    frame = _rerank_frame([[0.0, 6.0], [0.0, 3.1]])
    bare = rerank_takeaways(frame).sentences[0]
    assert "excludes 0 in 0 of 2" in bare and "the verdict is the claims table's" in bare
    assert not any(re.search(rf"\b{v}\b", bare) for v in VERDICTS)
    claim = ClaimRow(RERANK_CLAIM[0], "goal", RERANK_CLAIM[1], None, ours=2.7, low=0.4, high=5.5, verdict="holds")
    pooled = rerank_takeaways(frame, claim).sentences[0]
    assert "unique id. (look-alikes): holds (ours +2.7, 95% CI [+0.4, +5.5])" in pooled
    assert "a difference too small for a single seed can still show" in pooled
    claim.verdict, claim.low = "not shown", -0.4
    assert "too small for a single seed" not in rerank_takeaways(frame, claim).sentences[0]
    aben = rerank_takeaways(frame).sentences[1]
    assert "raises destination accuracy from 21.9% to 96.4%" in aben and "raises BLEU-4 from 24.7 to 33.7" in aben
    assert "the reranked bin comes from the reranking listener" in aben


def test_the_ablation_takeaway_takes_its_verdicts_from_the_claims_rows():
    """Without a claims table the closing cell says the means and no verdict; with one, each of Table III's
    orderings gets the claims row's own verdict (here a (g) below (f) on the means that is only 'not shown')."""
    from crt_core.config import ABLATIONS
    from crt_core.experiments.results import aggregate
    from crt_core.report.prose.ablation_takeaways import ablation_takeaways
    from crt_core.report.tables.claims import ClaimRow

    abl = _ablation_frame()
    agg = aggregate(abl, ("CIDEr-D", "dest_accuracy"), by=("condition",))
    text = " ".join(ablation_takeaways(agg, ABLATIONS, runs=abl).sentences)
    assert "best condition is (f) with 97.3; the full model (g) has 93.9" in text
    assert not re.search(r"\bhold|not shown|contradicted", text) and "claims table's verdict" in text
    assert "(a) writes 1 and 2 distinct sentences" in text and "no target stream" in text
    rows = {("CRT (g) above (f)", "CIDEr-D"): ClaimRow("CRT (g) above (f)", "all streams best (Table III); context "
                                                       "helps", "CIDEr-D", 4.5, -3.4, -7.0, 0.2, "not shown")}
    text = " ".join(ablation_takeaways(agg, ABLATIONS, runs=abl, claims=rows).sentences)
    assert "CRT (g) above (f) on CIDEr-D: not shown (ours -3.4, 95% CI [-7.0, +0.2])" in text


def test_the_exercise_answer_is_true_whatever_the_numbers():
    from crt_core.report.prose.ablation_takeaways import change_answer

    assert change_answer(93.7, 97.1, "down").endswith("does not match this run")
    assert change_answer(93.7, 97.1, "up").endswith("'up' matches this run")
    assert "no change" in change_answer(93.7, 93.72, "up")
    with pytest.raises(ValueError):
        change_answer(1.0, 2.0, "sideways")


def test_speed_and_measured_time_are_said_from_measurements(tmp_path):
    from crt_core.report.prose.notebook_time import measured_time, speedup_words

    assert speedup_words(0.52, 0.358) == "1.5× faster" and speedup_words(120.0, 0.36) == "333× faster"
    assert speedup_words(0.36, 0.35).startswith("about as fast") and speedup_words(0.3, 0.6).startswith("slower")
    record = tmp_path / "timing.json"
    assert "no measured time" in measured_time("01_x.ipynb", record)
    record.write_text(json.dumps({"profile": "default", "commit": "abc", "runs_finished_before_start": 0,
                                  "machine": {"cpu": "CPU", "logical_cores": 2},
                                  "notebooks": {"01_x.ipynb": {"seconds": 535.5}}}))
    line = measured_time("01_x.ipynb", record)
    assert "8 min 56 s (536 s)" in line and "profile default, commit abc" in line and "2 logical cores" in line
    assert "no entry for 02_y.ipynb" in measured_time("02_y.ipynb", record)
    record.write_text(json.dumps({"notebooks": {"01_x.ipynb": {"seconds": "soon"}}}))
    with pytest.raises(ValueError, match="notebooks.01_x.ipynb.seconds"):
        measured_time("01_x.ipynb", record)


def test_readme_blocks_state_only_their_records_numbers():
    """The README's generated blocks: the methods table (from the committed default runs), the timing paragraph
    (from timing.json) and the claims paragraph (from the claims table's verdicts), each checked against the
    record it was rendered from, and a planted wrong number caught."""
    from crt_core.experiments.results import aggregate, load_results
    from crt_core.jobs.job_timing import timing_paragraph
    from crt_core.report.prose.readme_results import methods_summary, results_paragraph
    from crt_core.report.prose.sentence_check import unsupported_numbers
    from crt_core.report.tables.table_format import Cell, Table
    from crt_core.report.tables.tables_methods import load_calibration_rows

    runs = REPO / "results" / "runs"
    df = load_results(runs, "default")
    if len(df):
        df = df[df["condition"] == "g"]
        metrics = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "dest_accuracy", "unique_id_share")
        agg = aggregate(df, tuple(m for m in metrics if m in df.columns), by=("method",))
        text = methods_summary(runs, "default")
        extra = [df["unique_id_reference_share"].mean()] if "unique_id_reference_share" in df else []
        for column in ("distinct_sentences", "test_objects", "best_epoch"):   # distinct sentences; the note's epochs
            if column in df:
                extra += [float(v) for v in pd.to_numeric(df[column], errors="coerce").dropna()]
        calibration = load_calibration_rows(REPO / "results" / "calibration" / "default.json")
        if isinstance(calibration, dict):                             # the constant-sentence row and note
            extra += [float(v) for v in calibration.get("constant sentence", {}).values()
                      if isinstance(v, (int, float))]
        assert unsupported_numbers(text, agg, derived=extra) == [], text
        assert unsupported_numbers(text.replace(text.split("| CRT | ")[1].split(" ")[0], "12.3", 1), agg, derived=extra)
    record = json.loads((REPO / "results" / "notebooks" / "timing.json").read_text())
    text = timing_paragraph(record)
    derived = [record["total_seconds"] / 60, (record["total_seconds"] - record["budget_seconds"]) / 60,
               record["budget_seconds"] / 60, 2.13, *range(1, 9)]   # torch "2.13.0"; the notebooks 01-08
    assert unsupported_numbers(text, record, derived=derived) == [], text
    seconds = f"03 {record['notebooks']['03_train_crt_and_baselines.ipynb']['seconds']:,.0f} s"
    planted = text.replace(seconds, "03 " + f"{float(seconds[3:-2].replace(',', '')) + 100:,.0f} s")
    assert planted != text and unsupported_numbers(planted, record, derived=derived)      # a wrong time is caught
    verdicts = ["holds", "holds", "holds", "contradicted", "not shown"]
    claims = Table(key="claims", title="claims", header=["verdict", "claim", "metric"],
                   rows=[[Cell(v), Cell(f"CRT above ABEN (claim {k})"), Cell("CIDEr-D")] for k, v in enumerate(verdicts)],
                   provenance={"profile": "default", "commit": "abc"})
    counts = [verdicts.count(v) for v in set(verdicts)] + [len(verdicts), *range(len(verdicts))]
    text = results_paragraph(claims)
    assert unsupported_numbers(text, counts) == [], text
    assert unsupported_numbers(text.replace("**3 hold**", "**7 hold**"), counts)


def test_table_notes_state_only_their_records_numbers():
    """A generated table note (the reranking rows' note of Tables II and III) against the committed default
    records it summarises, and a planted wrong number caught."""
    from crt_core.experiments.rerank_runs import load_rerank_results
    from crt_core.report.prose.sentence_check import unsupported_numbers
    from crt_core.report.tables.tables_methods import rerank_note

    rerank = load_rerank_results(REPO / "results" / "runs", "default")
    if rerank.empty:
        pytest.skip("no committed reranked runs")
    means = [rerank[rerank["method"] == m].select_dtypes("number").mean() for m in set(rerank["method"])]
    counts = [len(rerank[rerank["method"] == m]) for m in set(rerank["method"])]
    structural = ("0", "1", "95%", "25%", "33.3%")
    # "seed 1" / "seed 0" name the two listeners' seeds (crt_core.experiments.rerank_runs), not results
    for note in rerank_note(rerank):
        assert unsupported_numbers(note, rerank, means, counts, structural=structural) == [], note
        planted = re.sub(r"\d+ sentences/s reranked", "4321 sentences/s reranked", note, count=1)
        assert planted != note and unsupported_numbers(planted, rerank, means, counts, structural=structural)

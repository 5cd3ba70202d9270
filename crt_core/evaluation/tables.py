"""Results → the paper's tables, as Markdown and LaTeX, beside the paper's published numbers (DESIGN section 1).

:func:`write_all_tables` reads the run folders of one profile (:func:`crt_core.experiments.load_results`,
aggregated by :func:`crt_core.experiments.aggregate`: mean ± sample std over seeds) and writes into
``out_dir/<profile>/``:

- ``table1_parameters``: Table I, the hyperparameters actually used (from a run's ``config.json``) beside the
  paper's (Adam β = (0.9, 0.999), lr 5e-4, batch 15, 10 epochs, 6 layers, 8 heads, d_model 512, 59M params);
- ``table2_methods``: Table II, SAT / ABEN / ORT / CRT on BLEU4, ROUGE-L, METEOR, CIDEr-D, SPICE, with our
  extra checks (destination accuracy, target category / colour accuracy) in separate columns;
- ``table3_ablations``: Table III, CRT under the stream conditions (a)-(g) with (X_cont, x_dest, x_targ) marks;
- ``table_mos``: the mean opinion score (reference / ABEN / CRT), "not collected" until real ratings exist;
- ``table_errors``: the error analysis (STE, MTE, DE, SE, O) from the annotation sheet.

Rules every table follows: cells are "mean ± std" (one decimal, the paper's ×100 scale); the best of *our*
values per column is bold, and separately the best of the paper's, as the paper bolds its best method; a value
that does not exist is a word, never a number ("missing": no finished run; "n/a (reason)": the metric could not
be computed, e.g. SPICE without its CoreNLP jars; "—": the paper's value is not given here); every table ends with
the provenance footer of :func:`crt_core.provenance.collect_provenance`.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ..checkpoint import read_json
from ..config import ABLATIONS, get_profile
from ..experiments import PAPER_METRICS, aggregate, load_results
from ..provenance import collect_provenance, spice_line
from .table_format import (CHECK, MISSING, NOT_GIVEN, Cell, Table, bold_best, is_number, latex_escape,  # noqa: F401
                           mean_std_text, number_cell, paper_cell, provenance_lines, short_spice_reason,
                           to_latex, to_markdown)

# ------------------------------------------------------------------------------------------ the paper's numbers
# Kambara & Sugiura 2021, Tables I-III, the MOS and the error analysis, as DESIGN section 1 lists them.
PAPER_TABLE_I: dict[str, str] = {
    "optimiser": "Adam (β1 = 0.9, β2 = 0.999)", "learning rate": "5e-4", "batch size": "15",
    "epochs (CRT)": "10", "epochs (ORT / SAT / ABEN)": "20 / 20 / 30", "encoder layers": "6",
    "decoder layers": "6", "attention heads": "8", "d_model": "512 (implied)", "trainable parameters (CRT)": "59M",
    "context regions N": "30", "visual feature": "ResNet-50 conv5 (2048-d); Up-Down for context",
}
PAPER_TABLE_II: dict[str, dict[str, tuple[float, float]]] = {
    "sat": {"BLEU4": (9.6, 0.5), "ROUGE-L": (36.1, 0.5), "METEOR": (17.2, 0.3), "CIDEr-D": (15.4, 0.7),
            "SPICE": (9.4, 0.6)},
    "aben": {"BLEU4": (15.2, 0.8), "ROUGE-L": (46.8, 1.0), "METEOR": (21.2, 0.8), "CIDEr-D": (18.2, 1.8),
             "SPICE": (23.4, 2.1)},
    "ort": {"BLEU4": (8.0, 1.2), "ROUGE-L": (39.4, 0.7), "METEOR": (17.3, 0.7), "CIDEr-D": (27.9, 2.8),
            "SPICE": (26.4, 1.3)},
    "crt": {"BLEU4": (14.9, 1.1), "ROUGE-L": (49.7, 1.0), "METEOR": (23.1, 0.7), "CIDEr-D": (96.6, 12.0),
            "SPICE": (44.0, 2.3)},
}
# Table III: only SPICE per row is given in DESIGN; the other metrics are not copied here (shown as "—").
PAPER_TABLE_III_SPICE: dict[str, tuple[float, float]] = {
    "a": (27.3, 2.2), "b": (29.5, 6.4), "c": (33.4, 1.1), "d": (33.0, 0.8), "e": (34.5, 2.5), "f": (42.5, 2.5),
    "g": (44.0, 2.3),
}
PAPER_MOS: dict[str, tuple[float, float]] = {"reference": (3.8, 1.2), "aben": (1.2, 0.4), "crt": (2.6, 1.5)}
PAPER_MOS_P = 8.8e-35
PAPER_ERRORS: dict[str, int] = {"STE": 22, "MTE": 12, "DE": 0, "SE": 7, "O": 2}
PAPER_ERROR_TOTALS = {"errors": 43, "samples with errors": 42, "samples": 100}

METHOD_NAMES = {"sat": "SAT", "aben": "ABEN", "ort": "ORT", "crt": "CRT"}
METHOD_ORDER = ("sat", "aben", "ort", "crt")
EXTRA_METRICS: dict[str, str] = {"dest_accuracy": "dest. acc.", "target_category_accuracy": "target cat.",
                                 "target_colour_accuracy": "target colour", "target_both_accuracy": "target both",
                                 "listener_target_accuracy": "listener target", "listener_dest_accuracy": "listener dest."}
ERROR_CATEGORIES = ("STE", "MTE", "DE", "SE", "O")


# ------------------------------------------------------------------------------------------------ the tables
def _lookup(agg: pd.DataFrame, method: str, condition: str) -> pd.Series | None:
    if agg.empty:
        return None
    hit = agg[(agg["method"] == method) & (agg["condition"] == condition)]
    return None if hit.empty else hit.iloc[0]


def _metric_cell(row: pd.Series | None, metric: str, spice_reason: str) -> Cell:
    """Our mean ± std; "missing" without a run; "n/a (reason)" when runs exist but the metric has no value."""
    if row is None:
        return Cell(MISSING)
    mean, std = row.get(f"{metric} mean"), row.get(f"{metric} std")
    if is_number(mean):
        return number_cell(mean, std)
    if metric == "SPICE":
        return Cell(f"n/a ({short_spice_reason(spice_reason)})")
    return Cell("n/a")


def _spice_note(prov: dict[str, Any]) -> str:
    spice = prov.get("SPICE", {})
    if spice.get("available now"):
        return "computed with SPICE 1.0 (Stanford CoreNLP 3.6.0)."
    return (f"n/a, never 0 or a substitute; the reason is in the provenance footer. Checkpoints were selected "
            f"by {prov.get('selection metric')} instead of SPICE.")


def _display_path(path: Path) -> str:
    from ..paths import display_path

    return display_path(path)


def _extra_present(df: pd.DataFrame) -> list[str]:
    return [m for m in EXTRA_METRICS if m in df.columns and pd.to_numeric(df[m], errors="coerce").notna().any()]


def _seed_note(agg: pd.DataFrame) -> str:
    if agg.empty:
        return "No finished runs for this profile: every cell of ours is 'missing'."
    ns = sorted({int(n) for n in agg["n"]})
    return (f"Ours: mean ± sample std (ddof = 1) over {', '.join(map(str, ns))} seed(s) per cell; "
            "'(n=1)' marks a single run, which has no std.")


def table_methods(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """Table II: the four methods, paper rows beside ours; extra checks in separate columns."""
    extras = _extra_present(df)
    agg = aggregate(df, PAPER_METRICS + tuple(extras)) if not df.empty else pd.DataFrame()
    reason = spice_line(prov)
    header = ["method", "values", *PAPER_METRICS, *(f"[extra] {EXTRA_METRICS[m]}" for m in extras)]
    rows: list[list[Cell]] = []
    for m in METHOD_ORDER:
        name = METHOD_NAMES[m]
        rows.append([Cell(name), Cell("paper"), *(paper_cell(PAPER_TABLE_II[m][k]) for k in PAPER_METRICS),
                     *(Cell(NOT_GIVEN) for _ in extras)])
        row = _lookup(agg, m, "g")
        rows.append([Cell(name), Cell("ours"), *(_metric_cell(row, k, reason) for k in PAPER_METRICS),
                     *(_metric_cell(row, k, reason) for k in extras)])
    cols = list(range(2, len(header)))
    bold_best(rows, cols, [list(range(0, len(rows), 2)), list(range(1, len(rows), 2))])
    notes = [_seed_note(agg), "Bold: the best paper value and, separately, the best of ours, per column.",
             f"SPICE: {_spice_note(prov)}"]
    if extras:
        notes.append("[extra] columns are ours only (the paper has none): destination accuracy of the rule-based "
                     "parser (crt_core.evaluation.destination) and target category/colour checks against the synthetic "
                     "metadata (crt_core.evaluation.target_check), and, where scored, the listener's target and destination "
                     "accuracy on the generated sentences (crt_core.evaluation.listener), ×100.")
    return Table("table2_methods", "Table II: comparison of the methods (BLEU4, ROUGE-L, METEOR, CIDEr-D, SPICE; "
                 "×100)", header, rows, notes, prov)


def table_ablations(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """Table III: CRT under the conditions (a)-(g), with (X_cont, x_dest, x_targ) marks."""
    crt = df[df["method"] == "crt"] if not df.empty else df
    extras = _extra_present(crt) if not crt.empty else []
    agg = aggregate(crt, PAPER_METRICS + tuple(extras)) if not crt.empty else pd.DataFrame()
    reason = spice_line(prov)
    header = ["cond.", "X_cont", "x_dest", "x_targ", "values", *PAPER_METRICS,
              *(f"[extra] {EXTRA_METRICS[m]}" for m in extras)]
    rows: list[list[Cell]] = []
    for cond, streams in ABLATIONS.items():
        marks = [Cell(CHECK if s in streams else "") for s in ("context", "destination", "target")]
        paper = [paper_cell(PAPER_TABLE_III_SPICE[cond]) if k == "SPICE" else Cell(NOT_GIVEN)
                 for k in PAPER_METRICS]
        rows.append([Cell(f"({cond})"), *marks, Cell("paper"), *paper, *(Cell(NOT_GIVEN) for _ in extras)])
        row = _lookup(agg, "crt", cond)
        rows.append([Cell(f"({cond})"), *[Cell(c.text) for c in marks], Cell("ours"),
                     *(_metric_cell(row, k, reason) for k in PAPER_METRICS),
                     *(_metric_cell(row, k, reason) for k in extras)])
    cols = list(range(5, len(header)))
    bold_best(rows, cols, [list(range(0, len(rows), 2)), list(range(1, len(rows), 2))])
    notes = [_seed_note(agg), "Bold: the best paper value and, separately, the best of ours, per column.",
             "— (not given here): the paper's Table III also reports BLEU4, ROUGE-L, METEOR and CIDEr-D per "
             "condition; those numbers are not in this project's design notes and are not copied here, so only "
             "the paper's SPICE per row is shown.",
             f"SPICE: {_spice_note(prov)}"]
    return Table("table3_ablations", "Table III: ablation of CRT's input streams (X_cont, x_dest, x_targ; ×100)",
                 header, rows, notes, prov)


def _parameters_run(results_dir: Path, profile: str) -> Path | None:
    """The run whose config fills Table I: CRT (g) with the lowest seed, else any run of the profile."""
    from ..provenance import run_dirs

    dirs = [d for d in run_dirs(results_dir, profile) if (d / "config.json").is_file()] \
        if results_dir.is_dir() else []
    crt = [d for d in dirs if read_json((d / "run.json")).get("method") == "crt"
           and read_json((d / "run.json")).get("condition") == "g"]
    return (crt or dirs or [None])[0]


def table_parameters(results_dir: Path, profile: str, prov: dict[str, Any]) -> Table:
    """Table I: the hyperparameters actually used (a run's config.json) beside the paper's."""
    run = _parameters_run(results_dir, profile)
    notes = []
    params: Any = MISSING
    if run is not None:
        cfg = read_json((run / "config.json"))
        prof = cfg["profile"]
        metrics_file = run / "metrics.json"
        if metrics_file.is_file():
            summary = read_json(metrics_file).get("train_summary", {})
            if is_number(summary.get("parameters")):
                params = f"{summary['parameters'] / 1e6:.2f}M" + ("" if cfg.get("method") == "crt" else
                                                                 f" ({cfg.get('method')})")
        schedule = (cfg.get("schedule") or {}).get("name", prof["train"].get("schedule"))
        notes.append(f"Ours: from {run.name}/config.json.")
    else:
        prof = get_profile(profile).to_dict()
        schedule = prof["train"]["schedule"]
        notes.append(f"No finished run: ours are the '{profile}' profile's settings, not a run's.")
    t, m, f, d = prof["train"], prof["model"], prof["features"], prof["data"]
    ep = t["epochs"]
    ours = {
        "optimiser": f"Adam (β1 = {t['betas'][0]}, β2 = {t['betas'][1]})", "learning rate": f"{t['lr']:g}",
        "batch size": str(t["batch_size"]), "epochs (CRT)": str(ep.get("crt", MISSING)),
        "epochs (ORT / SAT / ABEN)": f"{ep.get('ort', '?')} / {ep.get('sat', '?')} / {ep.get('aben', '?')}",
        "encoder layers": str(m["n_enc_layers"]), "decoder layers": str(m["n_dec_layers"]),
        "attention heads": str(m["n_heads"]), "d_model": str(m["d_model"]), "trainable parameters (CRT)": params,
        "context regions N": str(d["max_context"]),
        "visual feature": f"{f['backbone']} ({m['feat_dim']}-d) crops for all regions",
        "LR schedule": f"{schedule}" + (f" (warmup {t['warmup']})" if schedule == "noam" else ""),
    }
    rows = [[Cell(k), Cell(PAPER_TABLE_I.get(k, NOT_GIVEN)), Cell(str(v))] for k, v in ours.items()]
    notes.append("The paper does not state its LR schedule ('—'); ORT's released recipe used Noam warm-up.")
    return Table("table1_parameters", "Table I: hyperparameters, the paper's and those actually used",
                 ["parameter", "paper", "ours"], rows, notes, prov)


def table_mos(prov: dict[str, Any], ratings_csv: Path | None, key_csv: Path | None) -> Table:
    """The MOS table: "not collected" until a ratings CSV with at least one rating exists."""
    from .mos import analyse_mos, ratings_collected

    header = ["system", "paper MOS", "ours MOS", "ratings"]
    systems = ("reference", "aben", "crt")
    names = {"reference": "reference", "aben": "ABEN", "crt": "CRT"}
    collected = ratings_csv is not None and key_csv is not None and ratings_csv.is_file() and key_csv.is_file() \
        and ratings_collected(ratings_csv)
    notes = []
    if collected:
        res = analyse_mos(ratings_csv, key_csv)
        per = res["systems"]
        rows = [[Cell(names[s]), paper_cell(PAPER_MOS[s]),
                 number_cell(per[s]["mean"], per[s]["std"]) if s in per else Cell(MISSING),
                 Cell(str(per[s]["n"]) if s in per else "0")] for s in systems]
        test = res["test"]
        rows.append([Cell("CRT vs ABEN p"), Cell(f"{PAPER_MOS_P:.1e}"),
                     Cell(f"{test['p']:.1e}" if is_number(test.get("p")) else "n/a"),
                     Cell(f"{test['n_pairs']} pairs")])
        notes.append(f"Test: {test['name']}; effect size {test['effect_size_name']} = "
                     f"{test['effect_size']:.2f}." if is_number(test.get("effect_size")) else
                     f"Test: {test['name']}; effect size n/a.")
        notes.append(f"Ratings: {ratings_csv.name}; key: {key_csv.name}; {res['raters']} rater(s), "
                     f"{res['items']} item(s).")
    else:
        rows = [[Cell(names[s]), paper_cell(PAPER_MOS[s]), Cell("not collected"), Cell("0")] for s in systems]
        rows.append([Cell("CRT vs ABEN p"), Cell(f"{PAPER_MOS_P:.1e}"), Cell("not collected"), Cell("")])
        notes.append("No human ratings have been collected for this profile: write the blinded rating page with "
                     "`crt human mos` (notebook 06), have people rate it, check their CSVs with `crt human "
                     "import`, and save the stacked ratings as "
                     + (_display_path(ratings_csv) if ratings_csv else "<profile>_ratings.csv") + ".")
    bold_best(rows, [1], [[0, 1, 2]])
    bold_best(rows, [2], [[0, 1, 2]])
    return Table("table_mos", "Mean opinion score (1-5)", header, rows, notes, prov)


def table_errors(prov: dict[str, Any], sheet_csv: Path | None) -> Table:
    """The error analysis: counts per category from the annotation sheet, beside the paper's."""
    from .error_analysis import MEANINGS as meaning
    from .error_analysis import error_counts, read_sheet
    from .error_categories import PRIORITY

    header = ["category", "meaning", "paper", "ours", "labelled by"]
    notes = ["Paper: 100 random CRT outputs, 43 errors in 42 samples, each error in one category by its main cause."]
    if sheet_csv is not None and sheet_csv.is_file():
        sheet = read_sheet(sheet_csv)
        counts = error_counts(sheet).set_index("category")
        rows = [[Cell(c), Cell(meaning[c]), Cell(str(PAPER_ERRORS[c])), Cell(counts.loc[c, "ours"]),
                 Cell(counts.loc[c, "labelled by"])] for c in ERROR_CATEGORIES]
        tot = counts.loc["total"]
        rows.append([Cell("total"), Cell("errors (samples with errors / samples)"),
                     Cell(f"{PAPER_ERROR_TOTALS['errors']} ({PAPER_ERROR_TOTALS['samples with errors']} / "
                          f"{PAPER_ERROR_TOTALS['samples']})"), Cell(tot["ours"]), Cell(tot["labelled by"])])
        notes.append(f"Ours: {sheet_csv.name}, {len(sheet)} sampled CRT test outputs, each in one category by its "
                     f"main cause (priority {', '.join(PRIORITY)}; an empty output is O). 'automatic' labels come "
                     "from crt_core.evaluation.error_categories: STE/MTE from the target's colour and shape "
                     "against the synthetic metadata (serious: the description fits another object; minor: one "
                     "wrong colour or a category of the same shape), DE from the destination parser, SE from "
                     "spatial expressions false in the scene, O from repetitions, broken grammar and empty "
                     "outputs; 'not annotated' means a human has not filled that column.")
    else:
        rows = [[Cell(c), Cell(meaning[c]), Cell(str(PAPER_ERRORS[c])), Cell(MISSING), Cell("")]
                for c in ERROR_CATEGORIES]
        rows.append([Cell("total"), Cell("errors (samples with errors / samples)"),
                     Cell(f"{PAPER_ERROR_TOTALS['errors']} ({PAPER_ERROR_TOTALS['samples with errors']} / "
                          f"{PAPER_ERROR_TOTALS['samples']})"), Cell(MISSING), Cell("")])
        notes.append("No annotation sheet yet: make it with crt_core.evaluation.error_analysis.error_sheet (notebook 06).")
    return Table("table_errors", "Error analysis of sampled CRT outputs", header, rows, notes, prov)


# ------------------------------------------------------------------------------------------------ writing
def default_paths(results_dir: Path, profile: str) -> dict[str, Path]:
    """Where the error sheet and MOS files of a profile live: beside ``results/runs``."""
    root = results_dir.parent
    return {"error_sheet": root / "error_analysis" / f"{profile}_sheet.csv",
            "mos_ratings": root / "mos" / f"{profile}_ratings.csv",
            "mos_key": root / "mos" / f"{profile}_key.csv"}


def build_tables(results_dir: str | Path, profile: str = "default", error_sheet: str | Path | None = None,
                 mos_ratings: str | Path | None = None, mos_key: str | Path | None = None) -> list[Table]:
    """All five tables of one profile (nothing written)."""
    results_dir = Path(results_dir)
    paths = default_paths(results_dir, profile)
    prov = collect_provenance(profile, results_dir)
    df = load_results(results_dir, profile) if results_dir.is_dir() else pd.DataFrame()
    return [table_parameters(results_dir, profile, prov), table_methods(df, prov), table_ablations(df, prov),
            table_mos(prov, Path(mos_ratings) if mos_ratings else paths["mos_ratings"],
                      Path(mos_key) if mos_key else paths["mos_key"]),
            table_errors(prov, Path(error_sheet) if error_sheet else paths["error_sheet"])]


def write_all_tables(results_dir: str | Path = "results/runs", out_dir: str | Path = "paper_tables",
                     profile: str = "default", **paths: str | Path | None) -> list[Path]:
    """Regenerate every table of ``profile`` into ``out_dir/<profile>/<table>.md`` and ``.tex``; returns the
    written files. ``paths`` may override ``error_sheet``, ``mos_ratings`` and ``mos_key``."""
    from ..paths import resolve

    results_dir, out = resolve(results_dir), resolve(out_dir) / profile
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for table in build_tables(results_dir, profile, **paths):
        for suffix, text in ((".md", to_markdown(table)), (".tex", to_latex(table))):
            path = out / f"{table.key}{suffix}"
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(text, encoding="utf-8")
            tmp.replace(path)
            written.append(path)
    return written


def plot_methods(results_dir: str | Path, profile: str, metrics: Sequence[str] = ("CIDEr-D", "ROUGE-L")):
    """Bars: ours (mean ± std over seeds) beside the paper's Table II, per method; a metric with no value of
    ours is drawn as an empty bar labelled "missing"."""
    import matplotlib.pyplot as plt
    import numpy as np

    from ..paths import resolve

    results_dir = resolve(results_dir)
    df = load_results(results_dir, profile) if results_dir.is_dir() else pd.DataFrame()
    agg = aggregate(df, tuple(metrics)) if not df.empty else pd.DataFrame()
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.0), squeeze=False)
    x = np.arange(len(METHOD_ORDER))
    for ax, metric in zip(axes[0], metrics):
        paper = [PAPER_TABLE_II[m][metric][0] for m in METHOD_ORDER]
        paper_err = [PAPER_TABLE_II[m][metric][1] for m in METHOD_ORDER]
        ax.bar(x - 0.2, paper, 0.4, yerr=paper_err, color="#999999", label="paper")
        means, errs = [], []
        for m in METHOD_ORDER:
            row = _lookup(agg, m, "g")
            mean = row.get(f"{metric} mean") if row is not None else None
            std = row.get(f"{metric} std") if row is not None else None
            means.append(float(mean) if is_number(mean) else 0.0)
            errs.append(float(std) if is_number(std) else 0.0)
            if not is_number(mean):
                ax.annotate(MISSING, (x[len(means) - 1] + 0.2, 0.5), ha="center", fontsize=7, rotation=90)
        ax.bar(x + 0.2, means, 0.4, yerr=errs, color="#3b7dd8", label=f"ours ({profile})")
        ax.set_xticks(x, [METHOD_NAMES[m] for m in METHOD_ORDER])
        ax.set_title(f"{metric} (×100)", fontsize=9)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return fig

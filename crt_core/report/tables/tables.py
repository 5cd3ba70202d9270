"""Results → the paper's tables, as Markdown and LaTeX, beside the paper's published numbers (its Tables I-III,
Sections V-C and V-D; :mod:`.paper_numbers`).

:func:`write_all_tables` reads the run folders of one profile (:func:`crt_core.experiments.results.load_results`,
aggregated by :func:`crt_core.experiments.results.aggregate`: mean ± sample std over seeds) and writes into
``out_dir/<profile>/``:

- ``table1_parameters``: Table I, the hyperparameters actually used (from a run's ``config.json``) beside the
  paper's (Adam β = (0.9, 0.999), lr 5e-4, batch 15, 10 epochs, 6 layers, 8 heads, d_model 512, 59M params);
- ``table2_methods``: Table II, SAT / ABEN / ORT / CRT on BLEU4, ROUGE-L, METEOR, CIDEr-D, SPICE in both
  scoring units, with the calibration rows, the identification and listener columns and our extra checks
  (:mod:`.tables_methods`); ``table2_methods_per_seed`` every run's values;
- ``table3_ablations``: Table III, CRT under the stream conditions (a)-(g) with (X_cont, x_dest, x_targ) marks
  and the paper's five metrics per condition; ``table3_ablations_per_seed``;
- ``claims``: every ordering the paper claims, with a paired image-bootstrap interval and a verdict
  (:mod:`.claims`); for the ``default`` profile the README's results paragraph is rewritten from it
  (:mod:`crt_core.report.prose.readme_results`);
- ``table_disambiguation`` (ours): per method and condition, unique identification of look-alike targets and how
  (spatial shares for look-alikes and others, true expressions, fitting descriptions, repeated colours;
  :mod:`.table_disambiguation`); ``table_expression_kinds`` (ours) beside it: per kind of spatial expression (source
  bin, position, neighbour), how often it is written and how often it is true, the references' shares as a row;
- ``table_mos``: the mean opinion score (reference / ABEN / CRT), "not collected" until real ratings exist;
- ``table_errors``: the error analysis (STE, MTE, DE, SE, O) from the annotation sheet.

Rules every table follows: cells are "mean ± std" (one decimal, the paper's ×100 scale); the best of *our*
values per column is bold, and separately the best of the paper's, as the paper bolds its best method; a value
that does not exist is a word, never a number ("missing": no finished run; "n/a (reason)": the metric could not
be computed, e.g. SPICE without its CoreNLP jars; "—": the paper's value is not given here); every table ends with
the provenance footer of :func:`crt_core.report.tables.provenance.collect_provenance`.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.patches import Patch
import numpy as np
import pandas as pd

from crt_core.config import get_profile
from crt_core.evaluation.error_categories import PRIORITY
from crt_core.experiments.rerank_runs import load_rerank_results
from crt_core.experiments.results import aggregate, load_results, run_dirs
from crt_core.experiments.variants import SCST_DIR, SCST_SUFFIX, variant_label
from crt_core.paths import display_path, project_root, read_json, resolve
from crt_core.report.blind_rows import MARK, blind_label, distinct_text, sees_target
from crt_core.report.tables.claims import N_BOOT, claim_rows, table_claims
from crt_core.report.human.error_analysis import MEANINGS as meaning, SAMPLES_ROW, error_counts, read_sheet
from crt_core.report.human.mos import analyse_mos, ratings_collected
from crt_core.report.tables.paper_numbers import (PAPER_ERROR_TOTALS, PAPER_ERRORS, PAPER_MOS, PAPER_MOS_P,
                                                  PAPER_TABLE_I, PAPER_TABLE_II)
from crt_core.report.tables.provenance import collect_provenance
from crt_core.report.prose.readme_results import results_block, update_readme
from crt_core.report.tables.table_disambiguation import table_disambiguation, table_expression_kinds
from crt_core.report.tables.table_format import (MISSING, NOT_GIVEN, Cell, Table, bold_best, is_number, number_cell,
                                                 paper_cell, to_latex, to_markdown)
from crt_core.report.tables.tables_methods import (METHOD_NAMES, METHOD_ORDER, drop_stale_listener, lookup,
                                                   per_seed_table, table_ablations, table_methods)

ERROR_CATEGORIES = ("STE", "MTE", "DE", "SE", "O")


def _display_path(path: Path) -> str:
    return display_path(path)


def _parameters_run(results_dir: Path, profile: str) -> Path | None:
    """The run whose config fills Table I: the faithful CRT (g) (no named variant) with the lowest seed, else any
    run of the profile."""
    dirs = [d for d in run_dirs(results_dir, profile) if (d / "config.json").is_file()] \
        if results_dir.is_dir() else []

    def faithful_crt_g(run_dir: Path) -> bool:
        run = read_json(run_dir / "run.json")
        return run.get("method") == "crt" and run.get("condition") == "g" and not run.get("variant")

    crt = sorted((d for d in dirs if faithful_crt_g(d)), key=lambda d: int(read_json(d / "run.json").get("seed", 0)))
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
                params = f"{summary['parameters']:,} ({summary['parameters'] / 1e6:.2f}M)" + ("" if cfg.get("method") == "crt" else
                                                                 f" ({cfg.get('method')})")
        schedule = (cfg.get("schedule") or {}).get("name", prof["train"].get("schedule"))
        what = ("the faithful CRT (g), no named variant, its lowest seed" if cfg.get("method") == "crt"
                and not read_json(run / "run.json").get("variant") else "no faithful CRT (g) run: another run")
        notes.append(f"Ours: from {run.name}/config.json ({what}): its epoch cap, its trainable parameters "
                     "(metrics.json) and its profile's settings.")
    else:
        prof = get_profile(profile).to_dict()
        schedule = prof["train"]["schedule"]
        notes.append(f"No finished run: ours are the '{profile}' profile's settings, not a run's.")
    t, m, f, d = prof["train"], prof["model"], prof["features"], prof["data"]
    ep = t["epochs"]
    run_epochs = cfg.get("epochs") if run is not None and cfg.get("method") == "crt" else None
    ours = {
        "optimiser": f"Adam (β1 = {t['betas'][0]}, β2 = {t['betas'][1]})", "learning rate": f"{t['lr']:g}",
        "batch size": str(t["batch_size"]), "epochs (CRT)": str(run_epochs if run_epochs is not None
                                                              else ep.get("crt", MISSING)),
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


def _interval_text(low: Any, high: Any, digits: int = 2) -> str:
    return f"[{low:.{digits}f}, {high:.{digits}f}]" if is_number(low) and is_number(high) else "n/a"


def table_mos(prov: dict[str, Any], ratings_csv: Path | None, key_csv: Path | None) -> Table:
    """The MOS table: "not collected" until a ratings CSV with at least one rating exists. Mean ± std of the
    ratings as the paper gives them, a 95% interval over items, the test over items and the raters' agreement
    (:func:`crt_core.report.human.mos.analyse_mos`)."""
    header = ["system", "paper MOS", "ours MOS", "95% interval (items)", "ratings"]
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
                 Cell(_interval_text(per[s]["low"], per[s]["high"]) if s in per else MISSING),
                 Cell(str(per[s]["n"]) if s in per else "0")] for s in systems]
        test, agree = res["test"], res["agreement"]
        rows.append([Cell("CRT vs ABEN p (interval: CRT − ABEN)"), Cell(f"{PAPER_MOS_P:.1e}"),
                     Cell(f"{test['p']:.1e}" if is_number(test.get("p")) else "n/a"),
                     Cell(_interval_text(test.get("low"), test.get("high"))),
                     Cell(f"{test['n_pairs']} items")])
        rows.append([Cell("rater agreement (α)"), Cell(NOT_GIVEN),
                     Cell(f"{agree['alpha']:.2f}" if is_number(agree.get("alpha")) else "n/a"), Cell(""),
                     Cell(f"{agree['raters']} raters")])
        effect = (f"effect size {test['effect_size_name']} = {test['effect_size']:.2f}"
                  if is_number(test.get("effect_size")) else "effect size n/a")
        diff = (f"; mean CRT − ABEN difference per item {test['mean_difference']:+.2f} (its 95% interval in the "
                f"row)" if is_number(test.get("mean_difference")) else "")
        notes.append(f"Test: {test['name']}, n = {test['n_pairs']} items; {effect}{diff}.")
        notes.append("Each 'ours MOS' is the mean ± sample std of all the system's ratings (the paper's form); the "
                     "interval is a 95% percentile bootstrap that resamples items (an item brings all its ratings), "
                     "since the ratings of one item are not independent.")
        notes.append(f"Agreement: {agree['name']} over {agree['raters']} rater(s) × {agree['units']} rated "
                     "sentences" + (f" ({agree['note']})" if agree.get("note") else "") + "; the paper gives none.")
        notes.append(f"Ratings: {ratings_csv.name}; key: {key_csv.name}; {res['raters']} rater(s), "
                     f"{res['items']} item(s).")
    else:
        rows = [[Cell(names[s]), paper_cell(PAPER_MOS[s]), Cell("not collected"), Cell(""), Cell("0")]
                for s in systems]
        rows.append([Cell("CRT vs ABEN p"), Cell(f"{PAPER_MOS_P:.1e}"), Cell("not collected"), Cell(""), Cell("")])
        notes.append("No human ratings have been collected for this profile: write the blinded rating page with "
                     "`crt human mos` (notebook 06), have people rate it, check their CSVs with `crt human "
                     "import`, and save the stacked ratings as "
                     + (_display_path(ratings_csv) if ratings_csv else "<profile>_ratings.csv") + ".")
    bold_best(rows, [1], [[0, 1, 2]])
    bold_best(rows, [2], [[0, 1, 2]])
    return Table("table_mos", "Mean opinion score (1-5)", header, rows, notes, prov)


def table_errors(prov: dict[str, Any], sheet_csv: Path | None) -> Table:
    """The error analysis: counts per category from the annotation sheet, beside the paper's; then the errors
    (a sample counts once in every category marked for it) and the samples with at least one error."""

    header = ["category", "meaning", "paper", "ours", "labelled by"]
    notes = [f"Paper: {PAPER_ERROR_TOTALS['samples']} random CRT outputs, {PAPER_ERROR_TOTALS['errors']} errors in "
             f"{PAPER_ERROR_TOTALS['samples with errors']} samples, each error in one category by its main cause."]
    paper_totals = [Cell(str(PAPER_ERROR_TOTALS["errors"])),
                    Cell(f"{PAPER_ERROR_TOTALS['samples with errors']} / {PAPER_ERROR_TOTALS['samples']}")]
    total_names = [Cell("errors"), Cell("samples with an error")]
    total_meanings = [Cell("all categories: a sample counts once in each category marked for it"),
                      Cell("samples with at least one error / samples")]
    if sheet_csv is not None and sheet_csv.is_file():
        sheet = read_sheet(sheet_csv)
        counts = error_counts(sheet).set_index("category")
        rows = [[Cell(c), Cell(meaning[c]), Cell(str(PAPER_ERRORS[c])), Cell(counts.loc[c, "ours"]),
                 Cell(counts.loc[c, "labelled by"])] for c in ERROR_CATEGORIES]
        tot, samples = counts.loc["total"], counts.loc[SAMPLES_ROW]
        rows.append([total_names[0], total_meanings[0], paper_totals[0], Cell(tot["ours"]), Cell(tot["labelled by"])])
        rows.append([total_names[1], total_meanings[1], paper_totals[1], Cell(samples["ours"]),
                     Cell(samples["labelled by"])])
        by = set(counts.loc[list(ERROR_CATEGORIES), "labelled by"])
        notes.append(f"Ours: {sheet_csv.name}, {len(sheet)} sampled CRT test outputs. Multi-label rule: a sample "
                     f"counts once in every category marked for it, so the categories add up to the errors "
                     f"({tot['count']}), not to the samples with an error ({samples['count']}); "
                     f"{samples['labelled by']}.")
        if any("automatic" in b for b in by):
            notes.append(f"'automatic' labels put each sample in at most one category, by its main cause (priority "
                         f"{', '.join(PRIORITY)}; an empty output is O); they come from "
                         "crt_core.evaluation.error_categories: STE/MTE from the target's colour and shape "
                         "against the synthetic metadata (serious: the description fits another object; minor: one "
                         "wrong colour or a category of the same shape), DE from the destination parser, SE from "
                         "spatial expressions false in the scene, O from repetitions, broken grammar and empty "
                         "outputs.")
        if "not annotated" in by:
            notes.append("'not annotated' means a human has not filled that column.")
    else:
        rows = [[Cell(c), Cell(meaning[c]), Cell(str(PAPER_ERRORS[c])), Cell(MISSING), Cell("")]
                for c in ERROR_CATEGORIES]
        rows += [[name, m, paper, Cell(MISSING), Cell("")]
                 for name, m, paper in zip(total_names, total_meanings, paper_totals)]
        notes.append("No annotation sheet yet: make it with crt_core.report.human.error_analysis.error_sheet (notebook 06).")
    return Table("table_errors", "Error analysis of sampled CRT outputs", header, rows, notes, prov)


# ------------------------------------------------------------------------------------------------ writing
def default_paths(results_dir: Path, profile: str) -> dict[str, Path]:
    """Where the error sheet, MOS files, calibration and listener report of a profile live: beside
    ``results/runs``."""
    root = results_dir.parent
    return {"error_sheet": root / "error_analysis" / f"{profile}_sheet.csv",
            "mos_ratings": root / "mos" / f"{profile}_ratings.csv",
            "mos_key": root / "mos" / f"{profile}_key.csv",
            "calibration": root / "calibration" / f"{profile}.json",
            "listener_report": root / "listener" / profile / "report.json"}


def build_tables(results_dir: str | Path, profile: str = "default", error_sheet: str | Path | None = None,
                 mos_ratings: str | Path | None = None, mos_key: str | Path | None = None,
                 claims: bool = True, n_boot: int | None = None) -> list[Table]:
    """All tables of one profile (nothing written). ``claims=False`` leaves out the claims table (it scores
    every run's predictions once, then reads ``RUN/object_scores.json``)."""
    results_dir = Path(results_dir)
    paths = default_paths(results_dir, profile)
    prov = collect_provenance(profile, results_dir)
    df = load_results(results_dir, profile) if results_dir.is_dir() else pd.DataFrame()
    df = drop_stale_listener(df, results_dir)
    rerank = load_rerank_results(results_dir, profile) if results_dir.is_dir() else pd.DataFrame()
    sheet = Path(error_sheet) if error_sheet else paths["error_sheet"]
    ratings = Path(mos_ratings) if mos_ratings else paths["mos_ratings"]
    key = Path(mos_key) if mos_key else paths["mos_key"]
    tables = [table_parameters(results_dir, profile, prov),
              table_methods(df, prov, paths["calibration"], paths["listener_report"], rerank),
              per_seed_table(df, prov, "table2_methods_per_seed"),
              table_ablations(df, prov, paths["listener_report"], rerank, paths["calibration"]),
              per_seed_table(df, prov, "table3_ablations_per_seed"),
              table_disambiguation(df, prov), table_expression_kinds(df, prov),
              table_mos(prov, ratings, key), table_errors(prov, sheet)]
    if claims:
        n_boot = n_boot or N_BOOT
        tables.append(table_claims(claim_rows(results_dir, df, prov, sheet, ratings, key, n_boot=n_boot,
                                              profile=profile), prov,
                                   n_boot=n_boot))
    return tables


def write_all_tables(results_dir: str | Path = "results/runs", out_dir: str | Path = "paper_tables",
                     profile: str = "default", readme: str | Path | None = None, claims: bool = True,
                     **paths: str | Path | None) -> list[Path]:
    """Regenerate every table of ``profile`` into ``out_dir/<profile>/<table>.md`` and ``.tex``; returns the
    written table files. ``paths`` may override ``error_sheet``, ``mos_ratings`` and ``mos_key``.

    For the ``default`` profile the results paragraph of ``readme`` is rewritten in place from the claims table
    (:mod:`crt_core.report.prose.readme_results`; not in the returned list). ``readme=None`` means the project's README.md, and only
    when the tables go to the project's own ``paper_tables/default`` (a scale study or a test writing elsewhere
    leaves the README alone); other profiles never touch it."""
    results_dir, out = resolve(results_dir), resolve(out_dir) / profile
    out.mkdir(parents=True, exist_ok=True)
    written = []
    tables = build_tables(results_dir, profile, claims=claims, **paths)
    for table in tables:
        for suffix, text in ((".md", to_markdown(table)), (".tex", to_latex(table))):
            path = out / f"{table.key}{suffix}"
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(text, encoding="utf-8")
            tmp.replace(path)
            written.append(path)
    claims_table = next((t for t in tables if t.key == "claims"), None)
    if readme is None and out.resolve() == (project_root() / "paper_tables" / "default").resolve():
        readme = project_root() / "README.md"
    if profile == "default" and claims_table is not None and readme is not None:
        sheet = paths.get("error_sheet") or default_paths(results_dir, profile)["error_sheet"]
        update_readme(readme, results_block(results_dir, profile, claims_table, sheet_csv=sheet))
    return written


def run_counts_text(runs: pd.DataFrame, grid_ids: Sequence[str], footer_runs: int, profile: str) -> str:
    """What the finished runs of ``runs`` (:func:`crt_core.experiments.results.load_results`) are, against the
    grid's run ids (Tables II and III) and the provenance footer's "runs" (``footer_runs``: finished run folders):
    the grid's, the named CRT variants', the SCST fine-tunings (a row each, kept inside their run's folder) and
    any other; so the two counts differ by the fine-tunings."""
    ids = list(runs["run_id"]) if len(runs) else []
    methods = list(runs["method"]) if len(runs) else []
    scst = [i for i, m in zip(ids, methods) if str(m).endswith(SCST_SUFFIX)]
    grid_done = [i for i in ids if i in set(grid_ids)]
    variants = [i for i, m in zip(ids, methods) if variant_label(m) and i not in scst and i not in grid_done]
    other = len(ids) - len(scst) - len(grid_done) - len(variants)
    missing = len(set(grid_ids) - set(grid_done))
    parts = [f"{len(grid_done)} of the grid's {len(set(grid_ids))} (Tables II and III"
             + (f"; {missing} missing, their cells say 'missing')" if missing else ")"),
             f"{len(variants)} of the named CRT variants (crt_core.experiments.variants)",
             f"{len(scst)} SCST fine-tuning{'' if len(scst) == 1 else 's'} (a finished run fine-tuned after "
             f"cross-entropy by self-critical sequence training, Table II's '+ SCST' rows, each kept inside its "
             f"run's {SCST_DIR}/ folder)"]
    if other:
        parts.append(f"{other} other run{'' if other == 1 else 's'}")
    folders = len(ids) - len(scst)
    footer = (f"The tables' provenance footer says 'runs: {footer_runs}': it counts run folders, {folders} here, "
              f"and not the fine-tunings inside them." if footer_runs == folders else
              f"The tables' provenance footer says 'runs: {footer_runs}' (finished run folders), against {folders} "
              f"run folders read here.")
    return f"{len(ids)} finished runs of profile {profile!r}: {', '.join(parts)}. {footer}"


def plot_methods(results_dir: str | Path, profile: str, metrics: Sequence[str] = ("CIDEr-D", "ROUGE-L")):
    """Bars: ours (mean ± std over seeds, object unit) beside the paper's Table II, per method, each axis labelled
    with its metric; the legend names the data of each side (ours: the profile's data source, e.g. synthetic; the
    paper: real PFN-PIC) and the scoring unit, and the methods that see no target are marked (:mod:`crt_core.report.blind_rows`),
    hatched, with their distinct sentences over the test objects above their bars. A metric with no value of ours
    is drawn as an empty bar labelled "missing"."""
    results_dir = resolve(results_dir)
    df = load_results(results_dir, profile) if results_dir.is_dir() else pd.DataFrame()
    agg = aggregate(df, tuple(metrics)) if not df.empty else pd.DataFrame()
    source = str(collect_provenance(profile, results_dir).get("data source", "?")).split(" (")[0]
    seeds = sorted({int(n) for n in agg["n"]}) if len(agg) else []
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.6 * len(metrics), 3.6), squeeze=False)
    x = np.arange(len(METHOD_ORDER))
    names = [blind_label(METHOD_NAMES[m], m, "g") for m in METHOD_ORDER]
    for ax, metric in zip(axes[0], metrics):
        paper = [PAPER_TABLE_II[m][metric][0] for m in METHOD_ORDER]
        paper_err = [PAPER_TABLE_II[m][metric][1] for m in METHOD_ORDER]
        ax.bar(x - 0.2, paper, 0.4, yerr=paper_err, color="#999999", label="paper: real PFN-PIC (5 runs)")
        means, errs = [], []
        for m in METHOD_ORDER:
            row = lookup(agg, m, "g")
            mean = row.get(f"{metric} mean") if row is not None else None
            std = row.get(f"{metric} std") if row is not None else None
            means.append(float(mean) if is_number(mean) else 0.0)
            errs.append(float(std) if is_number(std) else 0.0)
            if not is_number(mean):
                ax.annotate(MISSING, (x[len(means) - 1] + 0.2, 0.5), ha="center", fontsize=7, rotation=90)
        blind = [not sees_target(m, "g") for m in METHOD_ORDER]
        bars = ax.bar(x + 0.2, means, 0.4, yerr=np.nan_to_num(errs), color="#3b7dd8")
        for k, bar in enumerate(bars):
            if blind[k]:
                bar.set_hatch("///")
                bar.set_facecolor("#9dbbe8")
                distinct = distinct_text(df, METHOD_ORDER[k], "g", short=True) if len(df) else None
                if distinct:
                    ax.annotate(f"{distinct}\nsentences", (x[k] + 0.2, means[k] + errs[k]), ha="center",
                                va="bottom", fontsize=6.5, xytext=(0, 4), textcoords="offset points")
        ax.set_xticks(x, names)
        ax.set_ylabel(f"{metric} (×100)")
        ax.set_title(f"{metric}: object unit (ours); the paper's unit is not stated", fontsize=8.5)
        ax.margins(y=0.18)
    n_seeds = "/".join(map(str, seeds)) or "0"
    handles = [Patch(color="#999999", label="paper: real PFN-PIC, mean ± std of 5 runs"),
               Patch(color="#3b7dd8", label=f"ours: {source} data, {profile} profile, {n_seeds} "
                                            f"seed{'' if n_seeds == '1' else 's'}"),
               Patch(facecolor="#9dbbe8", hatch="///", label=f"ours, {MARK} sees no target")]
    axes[0][0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.text(0.01, -0.02, f"{MARK} sees no target (hatched): such a run collapses to the few distinct sentences "
             "printed above its bar for all test objects. Ours are not the paper's numbers: other data, another "
             "scale.", fontsize=7, ha="left", va="top")
    fig.tight_layout()
    return fig

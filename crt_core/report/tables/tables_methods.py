"""Tables II and III in full beside the paper, and their per-seed supplements.

- ``table2_methods``: SAT / ABEN / ORT / CRT, the paper's row and ours in **both scoring units** (object: one
  sentence per test (image, object) against all its instructions; instruction: one sentence per test
  instruction against that instruction alone, from the ``"<metric>@instruction"`` columns of
  :func:`crt_core.experiments.results.load_results`, "missing" where a run has none), then the calibration rows
  marked as ours (constant sentence, nearest-neighbour copy, human leave-one-out; from
  ``results/calibration/<profile>.json``, written by :func:`.calibration.calibrate_dataset`);
- ``table3_ablations``: CRT under (a)-(g), the paper's five metrics per condition beside ours (object unit);
- both carry the **unique-identification share for look-alike targets** (``unique_id_share`` of
  :func:`.identification.identification_scores`, with the references' share as a row) and the **listener's
  target accuracy** on the outputs (``RUN/listener.json``, :func:`crt_core.experiments.listener_runs.listener_table`)
  with its accuracy on the test references as a reference row (``results/listener/<profile>/report.json``; not a
  ceiling: see :data:`REFERENCE_NOTE`);
- ``table2_methods_per_seed`` and ``table3_ablations_per_seed``: every run's own values.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from crt_core.config import ABLATIONS
from crt_core.evaluation.metrics import METRIC_KEYS
from crt_core.evaluation.object_scores import predictions_sha256
from crt_core.experiments.calibration import LOO_MEANING
from crt_core.experiments.results import aggregate
from crt_core.experiments.scst_runs import MAIN_JOB_SCST
from crt_core.experiments.variants import SCST_SUFFIX, VARIANTS, variant_label
from crt_core.report.blind_rows import CONSTANT_WHAT, MARK, blind_label, blind_note
from crt_core.report.tables.paper_numbers import PAPER_TABLE_II, PAPER_TABLE_III
from crt_core.report.tables.provenance import spice_line
from crt_core.report.tables.table_format import (CHECK, MISSING, NOT_GIVEN, Cell, Table, bold_best, is_number,
                                                 number_cell, paper_cell, short_spice_reason)

METHOD_NAMES = {"sat": "SAT", "aben": "ABEN", "ort": "ORT", "crt": "CRT"}
METHOD_ORDER = ("sat", "aben", "ort", "crt")


def method_name(method: str) -> str:
    """The row name of a method label: the paper's names, "[ours] CRT + <variant>" for a named CRT variant."""
    label = variant_label(method)
    return f"[ours] {label}" if label else METHOD_NAMES.get(method, method)
EXTRA_METRICS: dict[str, str] = {"dest_accuracy": "dest. acc.", "target_category_accuracy": "target cat.",
                                 "target_colour_accuracy": "target colour", "target_both_accuracy": "target both",
                                 "listener_dest_accuracy": "listener dest."}
ID_COLUMNS: dict[str, str] = {"unique_id_share": "[ours] unique id. (look-alikes)",
                              "listener_target_accuracy": "[ours] listener target"}
ID_MISSING = {"unique_id_share": "missing (run predates the check)",
              "listener_target_accuracy": "missing (no listener.json or stale)"}
ID_MISSING_NOTE = ("missing (run predates the check): metrics.json has no unique_id_share (written by "
                   "experiments.run_one since the identification check; re-evaluate the run). missing (no "
                   "listener.json or stale): the run was not scored by the eval listener "
                   "(crt_core.experiments.listener_runs.listener_table, notebook 07), no listener is trained for this profile, or its predictions changed since.")
INSTRUCTION = "@instruction"
UNIT_OBJECT = "object"
UNIT_INSTRUCTION = "instruction"
UNIT_NOTE = ("Scoring units: object = one generated sentence per test (image, object), scored against all that "
             "object's instructions (docs/design.md §1); instruction = one sentence per test instruction, scored "
             "against that instruction alone (the literal reading of the paper's '898 samples'). The paper does "
             "not state its unit.")
CALIBRATION_ROWS = ("constant sentence", "nearest-neighbour copy", "human leave-one-out")
LOO_UNIT = "a reference vs its object's other n − 1 references (not the methods' unit)"
REFERENCE_VALUES = "reference point"      # the "values" cell of the test-references row (it is not a ceiling)
LOO_NOTE = f"{LOO_MEANING[0].upper()}{LOO_MEANING[1:]} (crt_core.experiments.calibration)."
REFERENCE_NOTE = ("The 'test references' row (a reference point, not a ceiling): the references' own unique-identification "
                  "share, and the eval listener's target accuracy on the human test instructions. The listener reads the "
                  "canonical colour-and-category descriptions the models write better than the references' several "
                  "annotator styles and spatial expressions, so a method can score above the references there.")


# ------------------------------------------------------------------------------------------------ helpers
def lookup(agg: pd.DataFrame, method: str, condition: str) -> pd.Series | None:
    if agg.empty:
        return None
    hit = agg[(agg["method"] == method) & (agg["condition"] == condition)]
    return None if hit.empty else hit.iloc[0]


def metric_cell(row: pd.Series | None, metric: str, spice_reason: str, missing: str = MISSING) -> Cell:
    """Our mean ± std; ``missing`` without a run or column; "n/a (reason)" when SPICE has no value."""
    if row is None:
        return Cell(MISSING)
    mean, std = row.get(f"{metric} mean"), row.get(f"{metric} std")
    if is_number(mean):
        return number_cell(mean, std)
    if metric.startswith("SPICE"):
        return Cell(f"n/a ({short_spice_reason(spice_reason)})")
    return Cell(missing)


def spice_note(prov: dict[str, Any]) -> str:
    spice = prov.get("SPICE", {})
    if spice.get("available now"):
        return "computed with SPICE 1.0 (Stanford CoreNLP 3.6.0)."
    return (f"n/a, never 0 or a substitute; the reason is in the provenance footer. Checkpoints were selected "
            f"by {prov.get('selection metric')} instead of SPICE.")


def _present(df: pd.DataFrame, names: Any) -> list[str]:
    return [m for m in names if m in df.columns and pd.to_numeric(df[m], errors="coerce").notna().any()]


def extra_present(df: pd.DataFrame) -> list[str]:
    return _present(df, EXTRA_METRICS)


def seed_note(agg: pd.DataFrame) -> str:
    if agg.empty:
        return "No finished runs for this profile: every cell of ours is 'missing'."
    ns = sorted({int(n) for n in agg["n"]})
    return (f"Ours: mean ± sample std (ddof = 1) over {', '.join(map(str, ns))} seed(s) per cell; "
            "'(n=1)' marks a single run, which has no std.")


def _aggregate(df: pd.DataFrame, metrics: list[str]) -> pd.DataFrame:
    return aggregate(df, tuple(metrics)) if not df.empty else pd.DataFrame()


def _id_cells(row: pd.Series | None, reason: str) -> list[Cell]:
    return [metric_cell(row, m, reason, missing=ID_MISSING[m]) for m in ID_COLUMNS]


def drop_stale_listener(df: pd.DataFrame, results_dir: Path) -> pd.DataFrame:
    """Blank the ``listener_*`` values of runs whose ``listener.json`` scored other predictions than the run's
    ``predictions.jsonl`` now holds (its ``predictions_sha256`` differs); older files without a hash are kept."""
    cols = [c for c in df.columns if c.startswith("listener_")]
    if df.empty or not cols:
        return df
    df = df.copy()
    for i, run_id in df["run_id"].items():
        scored, preds = results_dir / run_id / "listener.json", results_dir / run_id / "predictions.jsonl"
        if not (scored.is_file() and preds.is_file()):
            continue
        sha = json.loads(scored.read_text(encoding="utf-8")).get("predictions_sha256")
        if sha is not None and sha != predictions_sha256(preds):
            df.loc[i, cols] = None
    return df


# ------------------------------------------------------------------------------------------------ reference rows
def load_calibration_rows(calibration_file: Path | None) -> dict[str, dict[str, float]] | str:
    """{row: {metric: value}} from a saved calibration, or the reason it is missing."""
    if calibration_file is None or not calibration_file.is_file():
        return "missing: run notebook 01"
    return json.loads(calibration_file.read_text(encoding="utf-8")).get("rows", {})


def listener_reference_accuracy(listener_report: Path | None) -> float | str:
    if listener_report is None or not listener_report.is_file():
        return "missing (no listener report)"
    ref = json.loads(listener_report.read_text(encoding="utf-8")).get("test_references", {})
    return ref.get("target_accuracy", "missing (report without test_references)")


def reference_id_share(df: pd.DataFrame) -> float | str:
    col = "unique_id_reference_share"
    vals = pd.to_numeric(df[col], errors="coerce").dropna() if col in df.columns else pd.Series(dtype=float)
    return float(vals.mean()) if len(vals) else ID_MISSING["unique_id_share"]


def _value_cell(v: float | str) -> Cell:
    return Cell(f"{v:.1f}", value=None) if is_number(v) else Cell(str(v))


def reference_row(lead: list[str], n_metrics: int, n_extras: int, df: pd.DataFrame,
                  listener_report: Path | None) -> list[Cell]:
    """The references' own identification share and the listener's accuracy on them (reference points, not
    ceilings: :data:`REFERENCE_NOTE`)."""
    return [*(Cell(t) for t in lead), *(Cell(NOT_GIVEN) for _ in range(n_metrics)),
            _value_cell(reference_id_share(df)), _value_cell(listener_reference_accuracy(listener_report)),
            *(Cell(NOT_GIVEN) for _ in range(n_extras))]


# ------------------------------------------------------------------------------------------------ Table II
RERANK_LABEL = "{name} + listener reranking"


def rerank_rows(rerank: pd.DataFrame | None, lead: Any, extras: list[str], reason: str,
                methods: tuple[str, ...] = METHOD_ORDER) -> list[list[Cell]]:
    """The "[ours] <method> + listener reranking" rows (``RUN/rerank/metrics.json``,
    :mod:`crt_core.experiments.rerank_runs`): the same columns as the method's own row, mean ± std over its
    reranked seeds. ``lead(name)`` gives the leading cells."""
    if rerank is None or rerank.empty:
        return []
    cols = [c for c in (*METRIC_KEYS, *ID_COLUMNS, *extras) if c in rerank.columns]
    agg = _aggregate(rerank, cols)
    rows = []
    for m in methods:
        row = lookup(agg, m, "g")
        if row is not None:
            rows.append([*lead(RERANK_LABEL.format(name=METHOD_NAMES[m])),
                         *(metric_cell(row, k, reason) for k in METRIC_KEYS), *_id_cells(row, reason),
                         *(metric_cell(row, k, reason) for k in extras)])
    return rows


DESTINATION_INPUT = {"sat": False, "aben": False, "ort": False, "crt": True}   # Table II: who is given the bin


def rerank_destination_text(rerank: pd.DataFrame) -> str | None:
    """What reranking does to each method's destination accuracy (the parser's, plain beam search against
    reranked, means over the reranked seeds), and why: the reranking score adds the listener's log-probability of
    the *requested* bin, so among a run's beam candidates one that names that bin wins, even for a method that is
    never given the destination. None without the plain runs' values."""
    if "plain_dest_accuracy" not in rerank.columns or "dest_accuracy" not in rerank.columns:
        return None
    parts, gained = [], []
    for m in METHOD_ORDER:
        sub = rerank[(rerank["method"] == m) & (rerank["condition"] == "g")]
        plain = pd.to_numeric(sub["plain_dest_accuracy"], errors="coerce").dropna()
        reranked = pd.to_numeric(sub["dest_accuracy"], errors="coerce").dropna()
        if plain.empty or reranked.empty:
            continue
        before, after = float(plain.mean()), float(reranked.mean())
        if f"{after:.1f}" == f"{before:.1f}":
            parts.append(f"{METHOD_NAMES[m]}'s stays at {after:.1f}")
        else:
            parts.append(f"reranking {'raises' if after > before else 'lowers'} {METHOD_NAMES[m]}'s from "
                         f"{before:.1f} to {after:.1f}")
            if after > before and not DESTINATION_INPUT.get(m, True):
                gained.append(METHOD_NAMES[m])
    if not parts:
        return None
    why = ("The score adds λ · log p_listener(destination | sentence) for the requested bin, so among the K beam "
           "candidates, which may name different bins, one that names the requested bin wins")
    if gained:
        why += (f": {' and '.join(gained)} {'is' if len(gained) == 1 else 'are'} never given the destination "
                "(Table II), so that destination comes from the listener, not from the speaker")
    return (f"Destination accuracy (the parser's, ×100, mean over the reranked seeds, plain beam search → reranked): "
            f"{'; '.join(parts)}. {why}.")


def rerank_note(rerank: pd.DataFrame | None) -> list[str]:
    """What the reranking rows are, with their chosen K and λ and the decoding cost, from the numbers; then what
    reranking does to the destination (:func:`rerank_destination_text`)."""
    if rerank is None or rerank.empty:
        return []
    parts = []
    for m in METHOD_ORDER:
        sub = rerank[(rerank["method"] == m) & (rerank["condition"] == "g")]
        if sub.empty:
            continue
        ks = ", ".join(f"K {int(k)} λ {lam:g}" for k, lam in zip(sub["K"], sub["lambda"]))
        parts.append(f"{METHOD_NAMES[m]} ({len(sub)} seed(s); {ks}): {sub['sentences_per_s'].mean():.0f} "
                     f"sentences/s reranked against {sub['plain_sentences_per_s'].mean():.0f} for plain beam "
                     f"search, measured in the same process ({sub['slowdown'].mean():.1f}× slower)")
    return ["[ours] '+ listener reranking' rows (crt_core.experiments.rerank_runs): the run's beam candidates "
            "rescored by log p_speaker + λ · log p_listener(target, destination); the reranking listener (seed 1) "
            "and the evaluation listener that fills the listener columns (seed 0) are both trained on the train split "
            "only; K and λ are chosen on the valid split per run. " + "; ".join(parts) + ". Not bolded."
            + (f" {dest}" if (dest := rerank_destination_text(rerank)) else "")]


def variant_methods() -> tuple[str, ...]:
    """The method labels of this repository's rows in the order the tables list them: the faithful CRT's SCST
    fine-tuning, then each named CRT variant of :data:`crt_core.experiments.variants.VARIANTS` in its order, each
    followed by its SCST fine-tuning (``<method>+scst``)."""
    return (f"crt{SCST_SUFFIX}", *(m for name in VARIANTS for m in (f"crt-{name}", f"crt-{name}{SCST_SUFFIX}")))


def variant_rows(agg: pd.DataFrame, extras: list[str], reason: str) -> list[list[Cell]]:
    """One "[ours] CRT + <variant>" row (object unit) per named CRT variant with finished runs, condition (g), in
    the order of :func:`variant_methods`."""
    rows = []
    present = set(agg["method"]) if len(agg) else set()
    for method in variant_methods():
        row = lookup(agg, method, "g") if method in present else None
        if row is None:
            continue
        rows.append([Cell(f"[ours] {variant_label(method)}"), Cell("ours"), Cell(UNIT_OBJECT),
                     *(metric_cell(row, k, reason) for k in METRIC_KEYS), *_id_cells(row, reason),
                     *(metric_cell(row, k, reason) for k in extras)])
    return rows


def table_methods(df: pd.DataFrame, prov: dict[str, Any], calibration_file: Path | None = None,
                  listener_report: Path | None = None, rerank: pd.DataFrame | None = None) -> Table:
    """Table II: the four methods, the paper's row and ours in both units; calibration and reference rows."""
    extras = extra_present(df)
    inst = [f"{m}{INSTRUCTION}" for m in METRIC_KEYS]
    agg = _aggregate(df, [*METRIC_KEYS, *inst, *ID_COLUMNS, *extras])
    reason = spice_line(prov)
    header = ["method", "values", "unit", *METRIC_KEYS, *ID_COLUMNS.values(),
              *(f"[extra] {EXTRA_METRICS[m]}" for m in extras)]
    rows: list[list[Cell]] = []
    groups: dict[str, list[int]] = {"paper": [], UNIT_OBJECT: [], UNIT_INSTRUCTION: []}
    for m in METHOD_ORDER:
        name = METHOD_NAMES[m]
        groups["paper"].append(len(rows))
        rows.append([Cell(name), Cell("paper"), Cell("not stated (898 samples)"),
                     *(paper_cell(PAPER_TABLE_II[m][k]) for k in METRIC_KEYS),
                     *(Cell(NOT_GIVEN) for _ in (*ID_COLUMNS, *extras))])
        row = lookup(agg, m, "g")
        groups[UNIT_OBJECT].append(len(rows))
        ours = blind_label(name, m, "g")                # "SAT ‡": sees no target (crt_core.report.blind_rows)
        rows.append([Cell(ours), Cell("ours"), Cell(UNIT_OBJECT), *(metric_cell(row, k, reason) for k in METRIC_KEYS),
                     *_id_cells(row, reason), *(metric_cell(row, k, reason) for k in extras)])
        groups[UNIT_INSTRUCTION].append(len(rows))
        rows.append([Cell(ours), Cell("ours"), Cell(UNIT_INSTRUCTION),
                     *(metric_cell(row, k, reason, missing=f"{MISSING} (no {UNIT_INSTRUCTION}-unit scores)")
                       for k in inst),
                     *(Cell(MISSING if row is None else "see object unit") for _ in ID_COLUMNS),
                     *(Cell(MISSING if row is None else "see object unit") for _ in extras)])
    cols = list(range(3, 3 + len(METRIC_KEYS) + len(ID_COLUMNS) + len(extras)))
    bold_best(rows, cols, list(groups.values()))
    rows += rerank_rows(rerank, lambda name: [Cell(f"[ours] {name}"), Cell("ours"), Cell(UNIT_OBJECT)], extras,
                        reason)
    rows += variant_rows(agg, extras, reason)
    cal = load_calibration_rows(calibration_file)
    for name in CALIBRATION_ROWS:
        if isinstance(cal, str):
            cells = [Cell(cal) for _ in METRIC_KEYS]
        elif name in cal:
            cells = [Cell(f"{cal[name][k]:.1f}") if is_number(cal[name].get(k)) else Cell("n/a (not scored)")
                     for k in METRIC_KEYS]
        else:
            cells = [Cell("missing (not in the calibration: no feature store)") for _ in METRIC_KEYS]
        unit = LOO_UNIT if name == "human leave-one-out" else UNIT_OBJECT
        rows.append([Cell(f"[ours] {name}"), Cell("calibration"), Cell(unit), *cells,
                     *(Cell(NOT_GIVEN) for _ in (*ID_COLUMNS, *extras))])
    rows.append(reference_row(["[ours] test references", REFERENCE_VALUES, UNIT_OBJECT], len(METRIC_KEYS), len(extras),
                              df, listener_report))
    notes = [seed_note(agg), UNIT_NOTE,
             "Bold: the best per column within the paper's rows, within ours (object unit) and within ours "
             "(instruction unit) separately; calibration and reference rows are not bolded.",
             f"SPICE: {spice_note(prov)}",
             "[ours] rows and columns are not in the paper. Calibration (results/calibration/<profile>.json, "
             "crt_core.experiments.calibration): " + CONSTANT_WHAT + " (not the best constant there is: see the "
             "note on the rows marked " + MARK + "), "
             "the nearest-neighbour copy of a training instruction by target crop feature, and the human "
             "leave-one-out row. " + LOO_NOTE,
             "[ours] unique id. (look-alikes): share of outputs for targets with a look-alike that pick the target "
             "out of the scene alone (crt_core.evaluation.identification), ×100; the 'test references' row gives "
             "the references' share on the same targets. [ours] listener target: the eval listener's target "
             "accuracy on the outputs, ×100; the 'test references' row gives its accuracy on the references "
             "(crt_core.training.listener, results/listener/<profile>/report.json). " + REFERENCE_NOTE + " "
             + ID_MISSING_NOTE,
             "Calibration 'missing: run notebook 01': results/calibration/<profile>.json is written by "
             "calibration.calibrate_dataset (notebook 01, `crt data calibrate`)."]
    if extras:
        notes.append("[extra] columns: destination accuracy of the rule-based parser (crt_core.evaluation."
                     "destination), target category/colour checks against the synthetic metadata (crt_core."
                     "evaluation.target_check) and the listener's destination accuracy, ×100.")
    notes += [n for n in (blind_note(df[df["condition"] == "g"] if not df.empty else df, cal),) if n]
    notes += rerank_note(rerank)
    if any(variant_label(m) for m in agg.get("method", ())):
        notes.append("[ours] CRT + ...: named variants of CRT (g), this repository's extensions, not the paper's "
                     "model (crt_core.experiments.variants); mean ± std over their seeds, object unit.")
    if any(str(m).endswith(SCST_SUFFIX) for m in agg.get("method", ())):
        c = MAIN_JOB_SCST
        notes.append("[ours] ... + SCST: the run of each seed fine-tuned after cross-entropy by self-critical "
                     f"sequence training (Rennie et al. 2017; crt_core.experiments.scst_runs, the main job's "
                     f"settings): {c.samples} sampled sentences per object rewarded by CIDEr-D against the "
                     f"{'mean reward of the other samples' if c.baseline == 'mean' else 'greedy sentence reward'}, "
                     f"{c.epochs} epochs at lr {c.lr:g}, the epoch with the best valid reward kept"
                     + ("; no listener term (its reward listener has not passed its check on spatial references)."
                        if c.listener_weight == 0 else f"; listener term λ = {c.listener_weight:g}."))
    return Table("table2_methods", "Table II: comparison of the methods (BLEU4, ROUGE-L, METEOR, CIDEr-D, SPICE; "
                 "×100; object and instruction units)", header, rows, notes, prov)


# ------------------------------------------------------------------------------------------------ Table III
def table_ablations(df: pd.DataFrame, prov: dict[str, Any], listener_report: Path | None = None,
                    rerank: pd.DataFrame | None = None, calibration_file: Path | None = None) -> Table:
    """Table III: CRT under (a)-(g), with (X_cont, x_dest, x_targ) marks and the paper's five metrics; the
    conditions without x_targ are marked and noted (:mod:`crt_core.report.blind_rows`, beside the constant sentence of
    ``calibration_file``)."""
    crt = df[df["method"] == "crt"] if not df.empty else df
    extras = extra_present(crt) if not crt.empty else []
    agg = _aggregate(crt, [*METRIC_KEYS, *ID_COLUMNS, *extras])
    reason = spice_line(prov)
    header = ["cond.", "X_cont", "x_dest", "x_targ", "values", *METRIC_KEYS, *ID_COLUMNS.values(),
              *(f"[extra] {EXTRA_METRICS[m]}" for m in extras)]
    rows: list[list[Cell]] = []
    for cond, streams in ABLATIONS.items():
        marks = [CHECK if s in streams else "" for s in ("context", "destination", "target")]
        rows.append([Cell(f"({cond})"), *(Cell(t) for t in marks), Cell("paper"),
                     *(paper_cell(PAPER_TABLE_III[cond][k]) for k in METRIC_KEYS),
                     *(Cell(NOT_GIVEN) for _ in (*ID_COLUMNS, *extras))])
        row = lookup(agg, "crt", cond)
        rows.append([Cell(blind_label(f"({cond})", "crt", cond)), *(Cell(t) for t in marks), Cell("ours"),
                     *(metric_cell(row, k, reason) for k in METRIC_KEYS), *_id_cells(row, reason),
                     *(metric_cell(row, k, reason) for k in extras)])
    cols = list(range(5, len(header)))
    bold_best(rows, cols, [list(range(0, len(rows), 2)), list(range(1, len(rows), 2))])
    marks_g = [CHECK if s in ABLATIONS["g"] else "" for s in ("context", "destination", "target")]
    rows += rerank_rows(rerank, lambda name: [Cell("(g) + listener reranking"), *(Cell(t) for t in marks_g),
                                              Cell("ours")], extras, reason, methods=("crt",))
    rows.append(reference_row(["[ours] test references", "", "", "", REFERENCE_VALUES], len(METRIC_KEYS), len(extras),
                              crt, listener_report))
    notes = [seed_note(agg), "Scoring unit: object (one generated sentence per test (image, object), scored "
             "against all that object's instructions); the paper does not state its unit.",
             "Bold: the best paper value and, separately, the best of ours, per column.",
             f"SPICE: {spice_note(prov)}",
             "[ours] columns and the 'test references' row: as in Table II (unique identification of look-alike "
             "targets; the eval listener's target accuracy, with the references' values as a reference point). "
             + REFERENCE_NOTE + " " + ID_MISSING_NOTE,
             *(n for n in (blind_note(crt, load_calibration_rows(calibration_file)),) if n),
             *rerank_note(rerank if rerank is None or rerank.empty else rerank[rerank["method"] == "crt"])]
    return Table("table3_ablations", "Table III: ablation of CRT's input streams (X_cont, x_dest, x_targ; ×100; "
                 "object unit)", header, rows, notes, prov)


# ------------------------------------------------------------------------------------------------ per seed
def _seed_value(run: pd.Series, metric: str) -> Cell:
    v = run.get(metric)
    return Cell(f"{float(v):.1f}", value=float(v)) if is_number(v) else Cell(MISSING if metric != "SPICE" else "n/a")


def per_seed_table(df: pd.DataFrame, prov: dict[str, Any], key: str) -> Table:
    """Every run's own values (``key``: "table2_methods_per_seed" or "table3_ablations_per_seed")."""
    methods = key.startswith("table2")
    inst = [f"{m}{INSTRUCTION}" for m in METRIC_KEYS if f"{m}{INSTRUCTION}" in df.columns]
    metrics = [*METRIC_KEYS, *inst, *ID_COLUMNS]
    header = ["method" if methods else "cond.", "seed", "run", *METRIC_KEYS,
              *(f"{m.split('@')[0]} ({UNIT_INSTRUCTION})" for m in inst), *ID_COLUMNS.values()]
    rows: list[list[Cell]] = []
    if not df.empty:
        sel = df[df["condition"] == "g"] if methods else df[df["method"] == "crt"]
        order = {m: i for i, m in enumerate(METHOD_ORDER)}
        sel = sel.assign(_o=[order.get(m, 9) for m in sel["method"]]).sort_values(
            ["_o", "condition", "seed"] if methods else ["condition", "seed"])
        for _, run in sel.iterrows():
            lead = method_name(run["method"]) if methods else f"({run['condition']})"
            rows.append([Cell(lead), Cell(str(run["seed"])), Cell(run["run_id"]),
                         *(_seed_value(run, m) for m in metrics)])
    what = "methods (Table II)" if methods else "CRT conditions (Table III)"
    notes = ["One row per finished run; the main table shows their mean ± std.",
             "Scoring unit: object for the metric columns" + (", instruction where marked" if inst else
                                                              "; no run has instruction-unit scores yet") + ". "
             + UNIT_NOTE, "missing: the run has no such value; n/a: SPICE is not computed here."]
    if not rows:
        notes.insert(0, "No finished runs for this profile.")
    return Table(key, f"Per-seed values of the {what} (×100)", header, rows, notes, prov)

"""The disambiguation table: per method and condition, does the output single out look-alike targets, and how
(the diagnostics of :mod:`crt_core.evaluation.disambiguation` in every run's ``metrics.json``, mean ± std over
seeds). Ours, not the paper's: the paper claims CRT names look-alikes with spatial expressions but measures it in
no table.

A run evaluated before the diagnostics existed shows "missing (run predates the check)"; nothing is guessed.
"""
from __future__ import annotations

from typing import Any

import pandas as pd

from crt_core.experiments.results import aggregate
from crt_core.experiments.run_diagnostics import SAMPLES_PER_OBJECT
from crt_core.report.tables.table_format import MISSING, Cell, Table, number_cell
from crt_core.report.tables.tables_methods import METHOD_ORDER, method_name

COLUMNS: dict[str, str] = {
    "unique_id_share": "unique id. (look-alikes)",
    "spatial_share_lookalike": "spatial (look-alikes)",
    "spatial_share_other": "spatial (others)",
    "spatial_true_share": "spatial true",
    "description_fits_lookalike": "description fits (look-alikes)",
    # what needs the model itself (crt_core.experiments.run_diagnostics; CRT runs only)
    "sampled_spatial_share_lookalike": "spatial in samples (look-alikes)",
    "sampled_spatial_share_other": "spatial in samples (others)",
    "sampled_unique_id_any": "some sample identifies",
    "probe_lookalike": "look-alike probe",
    "probe_category": "category probe",
    "direction_prefers_true": "prefers true direction",
}
MODEL_COLUMNS = ("sampled_spatial_share_lookalike", "sampled_spatial_share_other", "sampled_unique_id_any",
                 "probe_lookalike", "probe_category", "direction_prefers_true")
PREDATES = "missing (run predates the check)"
NOT_APPLICABLE = "n/a"


def table_disambiguation(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """One row per (method, condition) with finished runs, then the test references' unique-identification
    share (a reference point for the first column)."""
    header = ["method", "condition", "seeds", *COLUMNS.values()]
    rows: list[list[Cell]] = []
    if not df.empty:
        agg = aggregate(df, tuple(COLUMNS))
        order = {m: k for k, m in enumerate(METHOD_ORDER)}
        agg = agg.assign(_o=agg["method"].map(lambda m: order.get(m, len(order)))).sort_values(["_o", "condition"])
        for _, r in agg.iterrows():
            cells = []
            rows_of = (df["method"] == r["method"]) & (df["condition"] == r["condition"])
            def checked(status: str) -> bool:        # the runs record the check, so a None means "n/a"
                return status in df.columns and df.loc[rows_of, status].notna().any()
            model_checked, output_checked = checked("run_diagnostics_status"), checked("disambiguation_status")
            for m in COLUMNS:
                mean, std = r.get(f"{m} mean"), r.get(f"{m} std")
                recorded = m in df.columns and df.loc[rows_of, m].notna().any()
                done = model_checked if m in MODEL_COLUMNS else output_checked
                missing = NOT_APPLICABLE if done else PREDATES
                cells.append(number_cell(mean, std) if recorded else Cell(missing))
            rows.append([Cell(method_name(r["method"])), Cell(f"({r['condition']})"),
                         Cell(str(int(r["n"]))), *cells])
    ref = df["unique_id_reference_share"].dropna() if "unique_id_reference_share" in df.columns else pd.Series()
    rows.append([Cell("test references"), Cell(""), Cell(""),
                 Cell(f"{float(ref.mean()):.1f}", value=float(ref.mean())) if len(ref) else Cell(MISSING),
                 *(Cell("") for _ in list(COLUMNS)[1:])])
    notes = ["All columns ×100, on the look-alike test targets (a target that shares its category and colours with "
             "another object of the scene) unless named 'others'. unique id.: the sentence, executed against the "
             "scene, leaves exactly the target (crt_core.evaluation.identification). spatial: the share of sentences "
             "with a spatial expression (a spatial phrase in the object phrase, a direction word, a neighbour or a "
             "source bin); a model that knows when one is needed writes it far more often for look-alikes than for "
             "others. spatial true: of the sentences whose spatial expressions can be checked, the share whose every "
             "one holds for the target. description fits: the target description fits the target itself.",
             "Beam-search output, one sentence per (image, object); the synthetic metadata decides, so the columns "
             "are n/a on the real PFN-PIC. spatial true is n/a where no sentence has a spatial expression to check.",
             "From the trained model (CRT (g) and its variants; n/a for the others): spatial in samples, the spatial shares over "
             f"{SAMPLES_PER_OBJECT} sentences per test object drawn at temperature 1 (a model that has learnt when "
             "one is needed draws it more often for look-alikes, even where beam search hides it); some sample "
             "identifies, the share of look-alike targets of which at least one draw singles the target out (what "
             "reranking can reach). Probes: test balanced accuracy of a linear probe on the encoder's target slot, "
             "fitted on train, for 'a look-alike is in the scene' and, as the positive control, the target's "
             "category (chance 50 for the first; n/a without the target stream). prefers true direction: over the "
             "look-alike test references whose target phrase says a direction, the share the model finds more "
             "likely than the same sentence with the direction flipped (chance 50)."]
    return Table("table_disambiguation", "Disambiguation of look-alike targets (ours)", header, rows, notes, prov)

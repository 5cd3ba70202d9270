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
from crt_core.report.table_format import MISSING, Cell, Table, number_cell
from crt_core.report.tables_methods import METHOD_ORDER, method_name

COLUMNS: dict[str, str] = {
    "unique_id_share": "unique id. (look-alikes)",
    "spatial_share_lookalike": "spatial (look-alikes)",
    "spatial_share_other": "spatial (others)",
    "spatial_true_share": "spatial true",
    "description_fits_lookalike": "description fits (look-alikes)",
}
PREDATES = "missing (run predates the check)"


def table_disambiguation(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """One row per (method, condition) with finished runs, then the test references' unique-identification
    share (the ceiling of the first column)."""
    header = ["method", "condition", "seeds", *COLUMNS.values()]
    rows: list[list[Cell]] = []
    if not df.empty:
        agg = aggregate(df, tuple(COLUMNS))
        order = {m: k for k, m in enumerate(METHOD_ORDER)}
        agg = agg.assign(_o=agg["method"].map(lambda m: order.get(m, len(order)))).sort_values(["_o", "condition"])
        for _, r in agg.iterrows():
            cells = []
            for m in COLUMNS:
                mean, std = r.get(f"{m} mean"), r.get(f"{m} std")
                recorded = m in df.columns and df.loc[(df["method"] == r["method"]) &
                                                      (df["condition"] == r["condition"]), m].notna().any()
                cells.append(number_cell(mean, std) if recorded else Cell(PREDATES))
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
             "are n/a on the real PFN-PIC."]
    return Table("table_disambiguation", "Disambiguation of look-alike targets (ours)", header, rows, notes, prov)

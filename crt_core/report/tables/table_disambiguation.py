"""The disambiguation table: per method and condition, does the output single out look-alike targets, and how
(the diagnostics of :mod:`crt_core.evaluation.disambiguation` in every run's ``metrics.json``, mean ± std over
seeds). Ours, not the paper's: the paper claims CRT names look-alikes with spatial expressions but measures it in
no table. :func:`table_expression_kinds`, beside it, splits the spatial columns by kind of expression (source bin,
position, neighbour; :mod:`crt_core.evaluation.expression_kinds`): how often each is written and how often it is
true, with the references' own shares as the last row.

A run evaluated before the diagnostics existed shows "missing (run predates the check)"; nothing is guessed.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from crt_core.evaluation.expression_kinds import KINDS, kind_key
from crt_core.experiments.results import aggregate
from crt_core.experiments.run_diagnostics import SAMPLES_PER_OBJECT
from crt_core.report.tables.table_format import MISSING, Cell, Table, number_cell
from crt_core.report.tables.tables_methods import METHOD_ORDER, method_name, variant_methods

COLUMNS: dict[str, str] = {
    "unique_id_share": "unique id. (look-alikes)",
    "spatial_share_lookalike": "spatial (look-alikes)",
    "spatial_share_other": "spatial (others)",
    "spatial_true_share": "spatial true",
    "description_fits_lookalike": "description fits (look-alikes)",
    "repeated_colour_share": "colour repeated (all)",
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
# The status each column's check records in metrics.json: a run that has it ran the check, so a missing value there
# is "n/a", and a run without it predates the check. None: the check always gives a number (any sentences have a
# repeated-colour share), so a run without the value predates it.
STATUS_OF: dict[str, str | None] = {**{m: "disambiguation_status" for m in COLUMNS},
                                    **{m: "run_diagnostics_status" for m in MODEL_COLUMNS},
                                    "repeated_colour_share": None}
# The references' counterpart of a column, shown in the "test references" row.
REFERENCE_OF = {"unique_id_share": "unique_id_reference_share",
                "repeated_colour_share": "reference_repeated_colour_share"}
KIND_COLUMNS: dict[str, str] = {kind_key(k, what): f"{k}: {label}" for k in KINDS
                                for what, label in (("written_lookalike", "written (look-alikes)"),
                                                    ("written_other", "written (others)"), ("true", "true"))}


def method_rows(df: pd.DataFrame, columns: Sequence[str], status_of: Mapping[str, str | None]) -> list[list[Cell]]:
    """One row per (method, condition) of ``df`` in the methods' order: the paper's methods first, then this
    repository's rows (:func:`~crt_core.report.tables.tables_methods.variant_methods`), each method's conditions
    in order (a variant's (f) beside its (g)); name, condition, seeds, then each of ``columns`` as mean ± std over
    seeds; a value no run recorded reads "n/a" where the runs record the check (``status_of[column]``, a metrics
    key) and "missing (run predates the check)" where they do not."""
    rows: list[list[Cell]] = []
    if df.empty:
        return rows
    agg = aggregate(df, tuple(columns))
    order = {m: k for k, m in enumerate((*METHOD_ORDER, *variant_methods()))}
    agg = agg.assign(_o=agg["method"].map(lambda m: order.get(m, len(order)))).sort_values(
        ["_o", "method", "condition"], kind="stable")
    for _, r in agg.iterrows():
        rows_of = (df["method"] == r["method"]) & (df["condition"] == r["condition"])
        cells = []
        for m in columns:
            mean, std = r.get(f"{m} mean"), r.get(f"{m} std")
            recorded = m in df.columns and df.loc[rows_of, m].notna().any()
            status = status_of.get(m)
            checked = status is not None and status in df.columns and df.loc[rows_of, status].notna().any()
            cells.append(number_cell(mean, std) if recorded else Cell(NOT_APPLICABLE if checked else PREDATES))
        rows.append([Cell(method_name(r["method"])), Cell(f"({r['condition']})"), Cell(str(int(r["n"]))), *cells])
    return rows


def reference_row(df: pd.DataFrame, columns: Sequence[str], reference_of: Mapping[str, str],
                  status: str | None = None) -> list[Cell]:
    """The "test references" row: for each of ``columns`` with a references' counterpart (``reference_of``), its
    mean over the runs (the same test references in every run); where no run recorded a value, "n/a" when some run
    records the check (``status``, a metrics key: nothing to count), else "missing"; blank without a counterpart."""
    checked = status is not None and status in df.columns and df[status].notna().any()
    cells = []
    for m in columns:
        key = reference_of.get(m)
        if key is None:
            cells.append(Cell(""))
            continue
        values = df[key].dropna() if key in df.columns else pd.Series(dtype=float)
        cells.append(Cell(f"{float(values.mean()):.1f}", value=float(values.mean())) if len(values)
                     else Cell(NOT_APPLICABLE if checked else MISSING))
    return [Cell("test references"), Cell(""), Cell(""), *cells]


def table_disambiguation(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """One row per (method, condition) with finished runs, then the test references' unique-identification
    and repeated-colour shares (reference points for those columns)."""
    header = ["method", "condition", "seeds", *COLUMNS.values()]
    rows = method_rows(df, tuple(COLUMNS), STATUS_OF)
    rows.append(reference_row(df, tuple(COLUMNS), REFERENCE_OF))
    notes = ["All columns ×100, on the look-alike test targets (a target that shares its category and colours with "
             "another object of the scene) unless named 'others'. unique id.: the sentence, executed against the "
             "scene, leaves exactly the target (crt_core.evaluation.identification). spatial: the share of sentences "
             "with a spatial expression (a spatial phrase in the object phrase, a direction word, a neighbour or a "
             "source bin); a model that knows when one is needed writes it far more often for look-alikes than for "
             "others. spatial true: of the sentences whose spatial expressions can be checked, the share whose every "
             "one holds for the target. description fits: the target description fits the target itself. "
             "colour repeated (all test targets, look-alikes or not): the share of sentences that write one colour "
             "word twice within one object description ('the silver and silver scissors'; a colour shared by the "
             "target and a neighbour, 'the white cup next to the white jar', is not a repeat; "
             "crt_core.evaluation.fluency), a fluency check, with the references' share in their row. Per kind of "
             "spatial expression: table_expression_kinds.",
             "Beam-search output, one sentence per (image, object); the synthetic metadata decides, so the columns "
             "but colour repeated are n/a on the real PFN-PIC. spatial true is n/a where no sentence has a spatial expression to check.",
             "condition: the paper's ablation of CRT's input streams (Table III); (f) is the full model without the "
             "context stream X_cont, (g) all three streams, and a variant's (f) row is that variant trained without "
             "X_cont (the paper's thesis tested on it: the claims row '[ours] CRT + all the variants (g) above (f)'). "
             "The baselines are (g): all the inputs they can see.",
             "From the trained model (CRT (g) and its variants' (g) runs; n/a for the others): spatial in samples, "
             "the spatial shares over "
             f"{SAMPLES_PER_OBJECT} sentences per test object drawn at temperature 1 (a model that has learnt when "
             "one is needed draws it more often for look-alikes, even where beam search hides it); some sample "
             "identifies, the share of look-alike targets of which at least one draw singles the target out (what "
             "reranking can reach). Probes: test balanced accuracy of a linear probe on the encoder's target slot, "
             "fitted on train, for 'a look-alike is in the scene' and, as the positive control, the target's "
             "category (chance 50 for the first; n/a without the target stream). prefers true direction: over the "
             "look-alike test references whose target phrase says a direction, the share the model finds more "
             "likely than the same sentence with the direction flipped (chance 50)."]
    return Table("table_disambiguation", "Disambiguation of look-alike targets (ours)", header, rows, notes, prov)


def table_expression_kinds(df: pd.DataFrame, prov: dict[str, Any]) -> Table:
    """The spatial columns of :func:`table_disambiguation` by kind of expression: one row per (method, condition)
    with finished runs, then the test references' shares of the same kinds."""
    header = ["method", "condition", "seeds", *KIND_COLUMNS.values()]
    rows = method_rows(df, tuple(KIND_COLUMNS), {m: "expression_kinds_status" for m in KIND_COLUMNS})
    rows.append(reference_row(df, tuple(KIND_COLUMNS), {m: "reference_" + m for m in KIND_COLUMNS},
                              status="expression_kinds_status"))
    notes = ["All columns ×100, per kind of spatial referring expression as the identification check reads it "
             "(crt_core.evaluation.expression_kinds): source bin, the bin the object is taken from ('the red can in "
             "the bottom left box'); position, a direction word in the target phrase outside bin names ('the left "
             "red can'); neighbour, a relation word and a description ('the red can next to the yellow bottle'). A "
             "sentence may write several kinds.",
             "written (look-alikes) / written (others): the share of the sentences for look-alike test targets (a "
             "target that shares its category and colours with another object of the scene) / for the other test "
             "targets that write that kind. true: of the sentences (all test targets) that write it, the share "
             "whose expression of that kind holds for the target (the bin is the target's; the direction picks the "
             "target out of its look-alikes by a margin; the neighbour is in the scene and nearer the target than "
             "any look-alike), n/a where none writes it. The look-alike shares times the look-alike targets are "
             "the per-kind counts behind table_disambiguation's spatial columns.",
             "Beam-search output, one sentence per (image, object); the test references row scores every reference "
             "instruction of the same objects the same way, the target to compare with. The synthetic metadata "
             "decides, so the columns are n/a on the real PFN-PIC."]
    return Table("table_expression_kinds", "Kinds of spatial expression: written and true (ours)", header, rows,
                 notes, prov)

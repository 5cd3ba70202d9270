"""``crt human import DIR/*.csv``: check the CSVs exported by the study pages and make the MOS / error tables.

Every CSV is checked against the study's hidden key (``DIR/key.csv``, :mod:`crt_core.report.human.human_pages`) before any
number is computed; the first problems found are reported together, each naming the file, the line (with its
row id) and the field, and the command exits 2:

- a missing column, a study id from another study ("a sheet from another key"), an unknown or repeated row id,
  an item id that is not the key's for that row;
- MOS: a rating that is not an integer 1-5, an empty rating (an item not rated); errors: a label that is not 0
  or 1, a row with no category and no "no error" mark, or with both;
- rows of the key missing from a sheet; a rater id that is empty, changes within a file, or appears in two files.

Then the existing analysis does the rest: MOS sheets are stacked into ``DIR/ratings.csv`` and go through
:func:`crt_core.report.human.mos.analyse_mos` and :func:`crt_core.report.tables.tables.table_mos` (mean ± std per system with a
95% interval over items, the Wilcoxon signed-rank test over items of CRT vs ABEN, Krippendorff's alpha, raters and
items); error sheets are merged into ``DIR/annotations.csv`` in :data:`crt_core.report.human.error_analysis.SHEET_COLUMNS`
form (an annotator may mark several categories for one sample; a label is 1 when at least half the annotators set
it) and go through :func:`crt_core.report.tables.tables.table_errors`. The tables are written as ``DIR/table_mos.md`` /
``DIR/table_errors.md`` and returned; their provenance footer describes the study itself (its id, runs, items and
the raters imported, :func:`crt_core.report.tables.provenance.study_provenance`), and a MOS study with fewer than the
paper's five raters returns a warning.
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from crt_core.errors import InputNotFound, UserError
from crt_core.paths import atomic_write_text, resolve
from crt_core.report.human.error_analysis import SHEET_COLUMNS, error_counts, read_sheet
from crt_core.report.human.human_pages import KEY_FILE, STUDY_FILE
from crt_core.report.human.mos import analyse_mos
from crt_core.report.tables.provenance import study_provenance
from crt_core.report.tables.tables import table_errors, table_mos, to_markdown

MAX_PROBLEMS = 12
PAPER_RATERS = 5                 # the paper's MOS had 5 subjects (Kambara & Sugiura 2021, section V-C)
IMPORT_RECORD = "imported.json"  # which raters the study's current table holds
MOS_COLUMNS = ("study", "rater", "row_id", "item_id", "rating")
ERROR_LABELS = ("STE", "MTE", "DE", "SE", "O")
ERROR_COLUMNS = ("study", "rater", "row_id", *ERROR_LABELS, "no_error")


class SheetError(UserError):
    """One or more problems in the imported CSVs; each line of the message names file, line and field."""


def find_study(csvs: Sequence[Path], study_dir: str | Path | None = None) -> Path:
    """The study folder: ``study_dir``, else the one folder holding the CSVs (it must hold study.json)."""
    if study_dir is not None:
        folder = Path(study_dir)
    else:
        folders = {p.resolve().parent for p in csvs}
        if len(folders) != 1:
            raise SheetError(f"the CSVs lie in {len(folders)} folders; pass --study DIR (the folder with "
                             f"{STUDY_FILE} and {KEY_FILE})")
        folder = folders.pop()
    if not (folder / STUDY_FILE).is_file() or not (folder / KEY_FILE).is_file():
        raise SheetError(f"{folder}: no {STUDY_FILE} / {KEY_FILE} here; pass --study DIR (written by "
                         "`crt human mos` or `crt human errors`)")
    return folder


def _read(path: Path) -> pd.DataFrame:
    if path.is_dir():
        raise SheetError(f"{path}: is a folder, not a CSV; pass the exported sheets (e.g. {path}/*.csv)")
    if not path.is_file():
        raise InputNotFound(f"{path}: not found")
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise SheetError(f"{path}: empty file (not even a header line); export the sheet again from the study "
                         f"page") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as err:
        raise SheetError(f"{path}: not a readable CSV ({err})") from None


def check_sheets(csvs: Sequence[Path], study: dict[str, Any], key: pd.DataFrame) -> list[pd.DataFrame]:
    """The CSVs as DataFrames (with a ``source`` column), or :class:`SheetError` listing what is wrong."""
    mos = study["kind"] == "mos"
    columns = MOS_COLUMNS if mos else ERROR_COLUMNS
    key_items = dict(zip(key["row_id"], key["item_id"])) if mos else {r: r for r in key["row_id"]}
    problems: list[str] = []
    raters: dict[str, Path] = {}
    sheets = []
    for path in csvs:
        table = _read(path)
        missing = [c for c in columns if c not in table.columns]
        if missing:
            problems.append(f"{path}: line 1: missing column(s) {missing} (expected {list(columns)})")
            continue
        seen: dict[str, int] = {}
        file_rater = None
        for i, row in enumerate(table.to_dict("records")):
            at = f"{path}: line {i + 2} (row {row['row_id'] or '?'})"
            if row["study"] != study["id"]:
                problems.append(f"{at}: field 'study': {row['study']!r} is another study's sheet (this key is "
                                f"{study['id']!r})")
                break
            rater = row["rater"].strip()
            if not rater:
                problems.append(f"{at}: field 'rater': empty")
            elif file_rater is None:
                file_rater = rater
            elif rater != file_rater:
                problems.append(f"{at}: field 'rater': {rater!r}, but this file is rater {file_rater!r}'s")
            rid = row["row_id"]
            if rid not in key_items:
                problems.append(f"{at}: field 'row_id': {rid!r} is not in the key")
                continue
            if rid in seen:
                problems.append(f"{at}: field 'row_id': {rid!r} already on line {seen[rid]}")
                continue
            seen[rid] = i + 2
            if mos:
                if row["item_id"] != key_items[rid]:
                    problems.append(f"{at}: field 'item_id': {row['item_id']!r}, the key says {key_items[rid]!r}")
                text = row["rating"].strip()
                if text == "":
                    problems.append(f"{at}: field 'rating': empty (item not rated)")
                elif text not in ("1", "2", "3", "4", "5"):
                    problems.append(f"{at}: field 'rating': expected an integer 1-5, got {row['rating']!r}")
            else:
                labels = {c: row[c].strip() for c in (*ERROR_LABELS, "no_error")}
                bad = [c for c, v in labels.items() if v not in ("0", "1")]
                for c in bad:
                    problems.append(f"{at}: field {c!r}: expected 0 or 1, got {row[c]!r}"
                                    + (" (item not annotated)" if row[c].strip() == "" else ""))
                if not bad:
                    n_err = sum(labels[c] == "1" for c in ERROR_LABELS)
                    if n_err == 0 and labels["no_error"] != "1":
                        problems.append(f"{at}: field 'no_error': 0 with no category marked (item not annotated)")
                    elif n_err and labels["no_error"] == "1":
                        problems.append(f"{at}: field 'no_error': 1 but {n_err} error categor(ies) marked")
        else:
            absent = [r for r in key_items if r not in seen]
            if absent:
                problems.append(f"{path}: field 'row_id': {len(absent)} of the key's {len(key_items)} rows are "
                                f"missing ({', '.join(absent[:5])}{', …' if len(absent) > 5 else ''})")
            if file_rater is not None:
                if file_rater in raters:
                    problems.append(f"{path}: line 2: field 'rater': rater {file_rater!r} is also in "
                                    f"{raters[file_rater]} (a rater twice)")
                raters.setdefault(file_rater, path)
        table["source"] = str(path)
        sheets.append(table)
        if len(problems) >= MAX_PROBLEMS:
            break
    if problems:
        more = " (first problems only)" if len(problems) >= MAX_PROBLEMS else ""
        raise SheetError(f"{len(problems)} problem(s) in the imported CSVs{more}:\n  " +
                         "\n  ".join(problems[:MAX_PROBLEMS]))
    return sheets


def blank_sheet(study_dir: str | Path, rater: str) -> pd.DataFrame:
    """The CSV a rater's page exports, with every answer empty: for raters who prefer a spreadsheet (fill the
    ``rating`` column, or the 0/1 columns), and for demonstrations."""
    folder = Path(study_dir)
    study = json.loads((folder / STUDY_FILE).read_text(encoding="utf-8"))
    key = pd.read_csv(folder / KEY_FILE, dtype=str, keep_default_na=False)
    if study["kind"] == "mos":
        return pd.DataFrame({"study": study["id"], "rater": rater, "row_id": key["row_id"],
                             "item_id": key["item_id"], "rating": ""})
    return pd.DataFrame({"study": study["id"], "rater": rater, "row_id": key["row_id"],
                         **{c: "" for c in (*ERROR_LABELS, "no_error")}})


def _provenance(study: dict[str, Any], key: pd.DataFrame, raters: list[str]) -> dict[str, Any]:
    """The table's footer from the study itself: its runs, its items and the imported raters."""
    if study["kind"] == "mos":
        n_items = key["item_id"].nunique()
        items = f"{n_items} items × {len(key) // max(n_items, 1)} sentences = {len(key)} rated rows"
    else:
        items = f"{len(key)} sampled outputs"
    return study_provenance(study, [resolve(r) for r in study.get("runs", [])], raters, items)


def merge_error_labels(sheets: Sequence[pd.DataFrame], key: pd.DataFrame) -> pd.DataFrame:
    """The key's error sheet with each category 1 when at least half the annotators set it, else 0; the
    automatic labels are replaced (``auto_labels`` empty: every count is a human's)."""
    stacked = pd.concat(sheets, ignore_index=True)
    out = key.copy()
    n = len(sheets)
    for c in ERROR_LABELS:
        votes = stacked.assign(v=stacked[c].astype(int)).groupby("row_id")["v"].sum()
        out[c] = [str(int(2 * votes[r] >= n)) for r in out["row_id"]]
    out["auto_labels"] = out["auto_cause"] = ""
    out["auto_reasons"] = out["auto_reasons"] if "auto_reasons" in out.columns else ""
    out["notes"] = f"{n} annotator(s): " + ", ".join(sorted(s["rater"].iloc[0] for s in sheets))
    return out[list(SHEET_COLUMNS)]


def _raters(sheets: Sequence[pd.DataFrame]) -> list[str]:
    return sorted(s["rater"].iloc[0].strip() for s in sheets)


def check_replacement(study_folder: Path, raters: Sequence[str], replace: bool) -> None:
    """Refuse (:class:`SheetError`) an import that would silently drop raters an earlier import of this study
    holds (``DIR/imported.json``), unless ``replace``. Re-importing the same sheets, or adding raters, is fine."""
    record = study_folder / IMPORT_RECORD
    if replace or not record.is_file():
        return
    earlier = json.loads(record.read_text(encoding="utf-8")).get("raters", [])
    dropped = sorted(set(earlier) - set(raters))
    if dropped:
        raise SheetError(f"{record}: the study's current table holds rater(s) {dropped} that these CSVs lack; "
                         f"import every sheet together (crt human import {study_folder}/*.csv) or pass "
                         f"--replace to replace that table")


def rater_warnings(kind: str, raters: Sequence[str]) -> list[str]:
    """A warning when a MOS study has fewer raters than the paper's five."""
    if kind == "mos" and len(raters) < PAPER_RATERS:
        return [f"only {len(raters)} rater(s); the paper's MOS had {PAPER_RATERS} subjects, and a mean over fewer "
                f"raters says more about them than about the systems"]
    return []


def import_study(csvs: Sequence[str | Path], study_dir: str | Path | None = None,
                 replace: bool = False) -> dict[str, Any]:
    """Check the CSVs (:func:`check_sheets`, :func:`check_replacement`) and write the stacked answers and the
    table; returns ``{"kind", "table" (a crt_core.report.tables.tables.Table), "markdown", "written": [paths],
    "analysis", "warnings"}``."""
    for path in map(Path, csvs):
        if path.is_dir():
            raise SheetError(f"{path}: is a folder, not a CSV; pass the exported sheets (e.g. {path}/*.csv)")
    study_folder = find_study([Path(p) for p in csvs], study_dir)
    key_path = study_folder / KEY_FILE
    paths = [Path(p) for p in csvs if Path(p).resolve() != key_path.resolve()]   # DIR/*.csv holds the key too
    paths = [p for p in paths if p.name not in ("ratings.csv", "annotations.csv")
             or p.resolve().parent != study_folder.resolve()]                    # nor our own outputs
    if not paths:
        raise SheetError(f"no rater CSV given (only the study's own files in {study_folder})")
    study = json.loads((study_folder / STUDY_FILE).read_text(encoding="utf-8"))
    key = pd.read_csv(key_path, dtype=str, keep_default_na=False)
    sheets = check_sheets(paths, study, key)
    raters = _raters(sheets)
    check_replacement(study_folder, raters, replace)
    prov = _provenance(study, key, raters)
    if study["kind"] == "mos":
        ratings = pd.concat(sheets, ignore_index=True)[["row_id", "item_id", "rater", "rating"]]
        out = study_folder / "ratings.csv"
        ratings.to_csv(out, index=False)
        analysis = analyse_mos(out, key_path)
        table = table_mos(prov, out, key_path)
    else:
        merged = merge_error_labels(sheets, key)
        out = study_folder / "annotations.csv"
        merged.to_csv(out, index=False)

        analysis = {"counts": error_counts(read_sheet(out)), "annotators": len(sheets)}
        table = table_errors(prov, out)
        table.notes.append(f"Annotators: {len(sheets)}; each may mark several categories for one sample, and a "
                           "category counts for a sample when at least half of the annotators marked it.")
    markdown = to_markdown(table)
    md_path = study_folder / f"{table.key}.md"
    md_path.write_text(markdown, encoding="utf-8")
    record = study_folder / IMPORT_RECORD
    atomic_write_text(record, json.dumps({"raters": raters, "sheets": sorted(p.name for p in paths)}, indent=1))
    return {"kind": study["kind"], "table": table, "markdown": markdown, "written": [out, md_path, record],
            "analysis": analysis, "warnings": rater_warnings(study["kind"], raters)}

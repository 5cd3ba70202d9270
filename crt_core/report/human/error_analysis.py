"""The error-analysis sheet: a seeded sample of CRT test outputs in the paper's error categories.

The paper (section V-D) classified 100 random CRT outputs: 43 errors in 42 samples, STE 22 (serious target
object error), MTE 12 (minor target object error), DE 0 (destination error), SE 7 (spatial referring
expression error: a wrong spatial expression for the target or destination), O 2 (others).

:func:`error_sheet` samples ``n`` (image, object) outputs of a run with ``numpy.random.default_rng(seed)`` and
writes one row each: key, image, target description, reference(s), generated sentence, one column per category
(1 = error, 0 = no error, empty = not yet annotated), ``auto_labels`` (the categories a program filled),
``auto_cause`` (the automatic main cause, or "correct") and ``auto_reasons`` (every rule that fired, secondary
errors included). The rules and the one-main-cause priority (STE, DE, SE, MTE, O; an empty output is O) are
:mod:`crt_core.evaluation.error_categories`: DE and O on any data, STE / MTE / SE on synthetic data, where the
generator's metadata describes every object of the scene. Each row has at most one automatic 1.

A person may change any label in the CSV: :func:`has_human_labels` sees a label that differs from what
``auto_cause`` implies, or one in a column the program left empty, and :func:`save_sheet` then never
overwrites the sheet. :func:`error_counts` tabulates a (possibly hand-completed) sheet and says which counts
are automatic.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from crt_core.config import get_profile
from crt_core.data.loading import load_scenes
from crt_core.data.prepare import ensure_dataset
from crt_core.data.records import DEST_NAMES, Scene, ref_key
from crt_core.errors import UnknownKey
from crt_core.evaluation.diagnostics import has_spatial_expression
from crt_core.evaluation.error_categories import CATEGORIES, classify_output
from crt_core.evaluation.predictions import load_predictions
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.experiments.grid import RunSpec
from crt_core.paths import project_root, resolve

AUTOMATIC = ("STE", "MTE", "DE", "SE", "O")      # decided by a program where the data allows (see above)
MEANINGS = {"STE": "serious target object error (colour and/or shape)",
            "MTE": "minor target object error (colour or shape)", "DE": "destination error",
            "SE": "spatial referring expression error", "O": "others (repetition, broken grammar, empty)"}
SHEET_COLUMNS = ("sample", "key", "image", "target", "dest_box", "references", "generated", *CATEGORIES,
                 "auto_labels", "auto_cause", "auto_reasons", "notes")
REFERENCE_SEPARATOR = " || "
SAMPLES_ROW = "samples with an error"   # the error_counts row of samples with at least one error


def read_predictions(run_dir: str | Path) -> dict[str, str]:
    """key → generated sentence from ``run_dir/predictions.jsonl`` (see :mod:`crt_core.experiments.grid`)."""
    rows = load_predictions(Path(run_dir) / "predictions.jsonl", required=("prediction",))
    return {key: row["prediction"] for key, row in rows.items()}


def _image_name(scene: Scene) -> str:
    """The image's path relative to the project root when it lies inside it, else as stored."""
    if not scene.image_path:
        return scene.image_file
    try:
        return str(Path(scene.image_path).resolve().relative_to(project_root()))
    except ValueError:
        return scene.image_path


def describe_target(meta: Mapping | None) -> str:
    """"blue and white tissue box" from synthetic metadata; "n/a (no metadata)" otherwise."""
    if meta is None:
        return "n/a (no metadata)"
    text = " and ".join(meta["colours"]) + " " + meta["category"]
    if meta.get("ambiguous"):
        text += f" ({meta.get('lookalikes', '?')} look-alike(s) in the scene)"
    return text


def auto_labels(sentence: str, scene: Scene, object_index: int) -> dict[str, int]:
    """The automatic labels of one output: category → 0/1 for each category decidable on this data, exactly
    the main cause 1 (:func:`crt_core.evaluation.error_categories.classify_output`)."""
    return classify_output(sentence, scene, object_index)["labels"]


def error_sheet(predictions: str | Path | Mapping[str, str], scenes: Sequence[Scene], n: int = 100,
                seed: int = 0) -> pd.DataFrame:
    """A seeded sample of ``n`` outputs (all of them when there are fewer) as an annotation sheet with
    :data:`SHEET_COLUMNS`. ``predictions`` is a run folder or a dict ref_key → sentence."""
    preds = read_predictions(predictions) if isinstance(predictions, (str, Path)) else dict(predictions)
    objects = {ref_key(s.image_file, i): (s, i) for s in scenes for i in range(len(s.objects))}
    unknown = [k for k in preds if k not in objects]
    if unknown:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {unknown[:5]}")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    keys = sorted(preds)
    chosen = sorted(np.random.default_rng(seed).choice(len(keys), size=min(n, len(keys)), replace=False))
    rows = []
    for k, idx in enumerate(chosen, 1):
        key = keys[idx]
        scene, index = objects[key]
        obj = scene.objects[index]
        meta = synthetic_meta(obj.extra)
        verdict = classify_output(preds[key], scene, index)
        labels = verdict["labels"]
        row = {"sample": k, "key": key, "image": _image_name(scene),
               "target": describe_target(meta), "dest_box": f"{obj.dest_box} ({DEST_NAMES[obj.dest_box]})",
               "references": REFERENCE_SEPARATOR.join(obj.instructions), "generated": preds[key]}
        row.update({c: labels.get(c, "") for c in CATEGORIES})
        row["auto_labels"] = ",".join(c for c in CATEGORIES if c in labels)
        row["auto_cause"] = verdict["cause"]
        row["auto_reasons"] = verdict["reasons"]
        row["notes"] = ""
        rows.append(row)
    return pd.DataFrame(rows, columns=list(SHEET_COLUMNS))


def write_sheet(sheet: pd.DataFrame, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.to_csv(path, index=False)
    return path


def read_sheet(path: str | Path) -> pd.DataFrame:
    """Read a (hand-completed) sheet; labels must be 0, 1 or empty. Errors name the file, line and field."""
    path = Path(path)
    sheet = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in ("key", *CATEGORIES, "auto_labels") if c not in sheet.columns]
    if missing:
        raise ValueError(f"{path}: line 1: missing column(s) {missing}")
    for c in CATEGORIES:
        for i, v in enumerate(sheet[c]):
            if v.strip() not in ("", "0", "1"):
                raise ValueError(f"{path}: line {i + 2}: field {c!r}: expected 0, 1 or empty, got {v!r}")
        sheet[c] = sheet[c].str.strip()
    return sheet


def error_counts(sheet: pd.DataFrame) -> pd.DataFrame:
    """Per category: ``count`` of errors (None when nobody annotated it), ``annotated`` rows, ``labelled by``
    (automatic | human | automatic + human | not annotated) and the display text ``ours``; then a ``total`` row
    (errors: a sample counts once in every category marked for it) and a :data:`SAMPLES_ROW` row (samples with at
    least one error; its ``labelled by`` says how many carry more than one category)."""
    n = len(sheet)
    rows = []
    counted = []
    for c in CATEGORIES:
        values = sheet[c].astype(str).str.strip()
        filled = values != ""
        auto = automatic_mask(sheet, c) & filled
        k = int(filled.sum())
        if k == 0:
            rows.append({"category": c, "count": None, "annotated": 0, "labelled by": "not annotated",
                         "ours": "not annotated"})
            continue
        count = int((values == "1").sum())
        counted.append(c)
        by = "automatic" if bool(auto[filled].all()) else ("human" if not bool(auto.any()) else
                                                            "automatic + human")
        text = str(count) if k == n else f"{count} ({k} of {n} annotated)"
        rows.append({"category": c, "count": count, "annotated": k, "labelled by": by, "ours": text})
    flags = sheet[counted].apply(lambda col: col.astype(str).str.strip() == "1") if counted else pd.DataFrame()
    errors = int(flags.to_numpy().sum()) if counted else 0
    per_sample = flags.sum(axis=1) if counted else pd.Series(dtype=int)
    with_error, several = int((per_sample >= 1).sum()), int((per_sample >= 2).sum())
    left = [c for c in CATEGORIES if c not in counted]
    text = f"{errors} ({with_error} / {n})" + (f"; {', '.join(left)} not annotated" if left else "")
    rows.append({"category": "total", "count": errors, "annotated": n, "labelled by":
                 "categories " + ", ".join(counted) if counted else "none", "ours": text})
    rows.append({"category": SAMPLES_ROW, "count": with_error, "annotated": n,
                 "labelled by": f"{several} with more than one category", "ours": f"{with_error} / {n}"})
    return pd.DataFrame(rows).astype({"count": "Int64"})


def automatic_mask(sheet: pd.DataFrame, c: str) -> pd.Series:
    """Rows whose label in column ``c`` is the program's: ``c`` is in ``auto_labels`` and the value is what it
    wrote (1 for ``auto_cause``, else 0; without an ``auto_cause`` column, any value)."""
    auto = sheet["auto_labels"].astype(str).map(lambda s, c=c: c in s.split(","))
    if "auto_cause" in sheet.columns:
        written = sheet["auto_cause"].astype(str).map(lambda cause, c=c: "1" if cause == c else "0")
        auto &= sheet[c].astype(str).str.strip() == written
    return auto


def has_human_labels(path: str | Path) -> bool:
    """Whether a saved sheet holds any label a human wrote: a non-empty label that is not the program's
    (:func:`automatic_mask`: in a column it left empty, or a value other than it wrote)."""
    sheet = read_sheet(path)
    return any(bool(((sheet[c] != "") & ~automatic_mask(sheet, c)).any()) for c in CATEGORIES)


def save_sheet(sheet: pd.DataFrame, path: str | Path) -> tuple[Path, str]:
    """Write the sheet unless a sheet with human labels is already there (annotation work is never
    overwritten); returns the path and what happened."""
    path = Path(path)
    if path.is_file() and has_human_labels(path):
        return path, f"kept {path.name}: it holds human labels (delete it by hand to start again)"
    write_sheet(sheet, path)
    return path, f"wrote {path.name} ({len(sheet)} rows)"


def make_error_sheet(profile: "str | object", results_dir: str | Path = "results/runs",
                     out_dir: str | Path = "results/error_analysis", n: int = 100, seed: int = 0,
                     run_seed: int | None = None) -> tuple[pd.DataFrame, Path, str]:
    """The sheet of the profile's CRT (all streams) run on its test split, saved as ``<profile>_sheet.csv``.
    ``run_seed`` defaults to the profile's first seed."""

    prof = get_profile(profile) if isinstance(profile, str) else profile   # a Profile keeps its data_root
    profile = prof.name
    run_seed = prof.seeds[0] if run_seed is None else run_seed
    run_dir = resolve(results_dir) / RunSpec("crt", "g", run_seed).run_id(profile)
    scenes = load_scenes(ensure_dataset(prof.data, progress=False), "validation")
    sheet = error_sheet(run_dir, scenes, n=n, seed=seed)
    path, status = save_sheet(sheet, resolve(out_dir) / f"{profile}_sheet.csv")
    return read_sheet(path), path, status


def labelled_by_words(counts: pd.DataFrame) -> str:
    """Who labelled the annotated categories of ``counts`` (:func:`error_counts`): "automatic", "human",
    "automatic + human", or several of these joined by " / "."""
    rows = counts[counts["category"].isin(CATEGORIES)]
    who = list(dict.fromkeys(str(w) for w in rows["labelled by"] if str(w) != "not annotated"))
    return " / ".join(who) or "nobody"


def zero_se_reason(counts: pd.DataFrame, generated: Sequence[str] | None) -> str | None:
    """Why SE counts 0, when it does because no sampled sentence holds a spatial expression to be false
    (:func:`crt_core.evaluation.diagnostics.has_spatial_expression`); None otherwise."""
    se = counts[counts["category"] == "SE"]["count"]
    if generated is None or not len(se) or se.iloc[0] is None or pd.isna(se.iloc[0]) or int(se.iloc[0]) != 0:
        return None
    spatial = sum(has_spatial_expression(str(g)) for g in generated)
    return None if spatial else (f"0: none of the {len(generated)} sentences\nholds a spatial expression,\n"
                                 "so none can be false")


def plot_counts(counts: pd.DataFrame, paper: dict[str, int] | None = None, generated: Sequence[str] | None = None):
    """Bars of our counts per category beside the paper's (categories nobody annotated are left out); the legend
    and title say who labelled ours (:func:`labelled_by_words`), and given the sampled ``generated`` sentences a
    zero SE says why (:func:`zero_se_reason`)."""
    paper = paper if paper is not None else {"STE": 22, "MTE": 12, "DE": 0, "SE": 7, "O": 2}
    rows = counts[counts["category"].isin(CATEGORIES)]
    x = np.arange(len(rows))
    who = labelled_by_words(counts)
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.bar(x - 0.2, [paper[c] for c in rows["category"]], 0.4, label="paper (of 100, human labels)", color="#999999")
    ours = [float(v) if v is not None and not pd.isna(v) else 0.0 for v in rows["count"]]
    bars = ax.bar(x + 0.2, ours, 0.4, label=f"ours (of {int(counts.iloc[-1]['annotated'])}, {who} labels)",
                  color="#3b7dd8")
    for b, v in zip(bars, rows["count"]):
        if v is None or pd.isna(v):
            ax.annotate("not\nannotated", (b.get_x() + b.get_width() / 2, 0.2), ha="center", fontsize=7)
    reason = zero_se_reason(counts, generated)
    if reason is not None:
        k = list(rows["category"]).index("SE")
        ax.annotate(reason, (x[k] + 0.2, 0.3), xytext=(x[k] + 0.2, max(ours + [1.0]) * 0.45), ha="center",
                    fontsize=7, arrowprops={"arrowstyle": "->", "lw": 0.6})
    ax.set_xticks(x, list(rows["category"]))
    ax.set_ylabel("errors")
    ax.set_title(f"Error categories of sampled CRT outputs (ours: {who} labels)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

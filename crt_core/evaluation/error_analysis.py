"""The error-analysis sheet: a seeded sample of CRT test outputs in the paper's error categories.

The paper (section V-D) classified 100 random CRT outputs: 43 errors in 42 samples, STE 22 (serious target
error), MTE 12 (minor target error), DE 0 (destination error), SE 7 (spatial referring
expression error: a wrong spatial expression for the target or destination), O 2 (other).

:func:`error_sheet` samples ``n`` (image, object) outputs of a run with ``numpy.random.default_rng(seed)`` and
writes one row each: key, image, target description, reference(s), generated sentence, one column per category
(1 = error, 0 = no error, empty = not yet annotated) and ``auto_labels``, the categories filled automatically:

- **DE** (any data): :func:`crt_core.evaluation.destination.parse_destination` of the sentence differs from the requested
  ``dest_box`` (no destination named counts as an error).
- **STE / MTE** (synthetic data only): :func:`crt_core.evaluation.target_check.check_target` against the generator's
  metadata. A wrong (or no) category is STE. With the right category, exactly one wrong colour word is MTE; two
  or more wrong colours describe another object, so they are STE.
- **SE / O** are left empty for a human.

:func:`error_counts` tabulates a (possibly hand-completed) sheet and says which counts are automatic.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..data.records import DEST_NAMES, Scene, ref_key
from .destination import parse_destination
from .target_check import check_target, synthetic_meta

CATEGORIES = ("STE", "MTE", "DE", "SE", "O")
AUTOMATIC = ("STE", "MTE", "DE")
SHEET_COLUMNS = ("sample", "key", "image", "target", "dest_box", "references", "generated", *CATEGORIES,
                 "auto_labels", "notes")
REFERENCE_SEPARATOR = " || "


def read_predictions(run_dir: str | Path) -> dict[str, str]:
    """key → generated sentence from ``run_dir/predictions.jsonl`` (see :mod:`crt_core.experiments`)."""
    from ..experiments import load_predictions

    rows = load_predictions(Path(run_dir) / "predictions.jsonl", required=("prediction",))
    return {key: row["prediction"] for key, row in rows.items()}


def _image_name(scene: Scene) -> str:
    """The image's path relative to the project root when it lies inside it, else as stored."""
    from ..paths import project_root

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


def auto_labels(sentence: str, dest_box: str, meta: Mapping | None) -> dict[str, int]:
    """The automatic labels of one output (see the module docstring); categories not decidable are absent."""
    labels = {"DE": int(parse_destination(sentence) != dest_box)}
    if meta is not None:
        check = check_target(sentence, meta)
        n_wrong = len(check["wrong_colours"])
        serious = (not check["category_ok"]) or n_wrong >= 2
        labels["STE"] = int(serious)
        labels["MTE"] = int(not serious and n_wrong == 1)
    return labels


def error_sheet(predictions: str | Path | Mapping[str, str], scenes: Sequence[Scene], n: int = 100,
                seed: int = 0) -> pd.DataFrame:
    """A seeded sample of ``n`` outputs (all of them when there are fewer) as an annotation sheet with
    :data:`SHEET_COLUMNS`. ``predictions`` is a run folder or a dict ref_key → sentence."""
    preds = read_predictions(predictions) if isinstance(predictions, (str, Path)) else dict(predictions)
    objects = {ref_key(s.image_file, i): (s, o) for s in scenes for i, o in enumerate(s.objects)}
    unknown = [k for k in preds if k not in objects]
    if unknown:
        raise KeyError(f"predictions for (image, object) keys not in the scenes: {unknown[:5]}")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    keys = sorted(preds)
    chosen = sorted(np.random.default_rng(seed).choice(len(keys), size=min(n, len(keys)), replace=False))
    rows = []
    for k, idx in enumerate(chosen, 1):
        key = keys[idx]
        scene, obj = objects[key]
        meta = synthetic_meta(obj.extra)
        labels = auto_labels(preds[key], obj.dest_box, meta)
        row = {"sample": k, "key": key, "image": _image_name(scene),
               "target": describe_target(meta), "dest_box": f"{obj.dest_box} ({DEST_NAMES[obj.dest_box]})",
               "references": REFERENCE_SEPARATOR.join(obj.instructions), "generated": preds[key]}
        row.update({c: labels.get(c, "") for c in CATEGORIES})
        row["auto_labels"] = ",".join(c for c in CATEGORIES if c in labels)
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
    (automatic | human | automatic + human | not annotated) and the display text ``ours``; then a ``total`` row:
    errors, and samples with at least one error."""
    n = len(sheet)
    rows = []
    counted = []
    for c in CATEGORIES:
        values = sheet[c].astype(str).str.strip()
        filled = values != ""
        auto = sheet["auto_labels"].astype(str).map(lambda s, c=c: c in s.split(",")) & filled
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
    with_error = int(flags.any(axis=1).sum()) if counted else 0
    left = [c for c in CATEGORIES if c not in counted]
    text = f"{errors} ({with_error} / {n})" + (f"; {', '.join(left)} not annotated" if left else "")
    rows.append({"category": "total", "count": errors, "annotated": n, "labelled by":
                 "categories " + ", ".join(counted) if counted else "none", "ours": text})
    return pd.DataFrame(rows).astype({"count": "Int64"})


def has_human_labels(path: str | Path) -> bool:
    """Whether a saved sheet holds any label a human wrote (a non-empty SE/O, or a label not in auto_labels)."""
    sheet = read_sheet(path)
    for c in CATEGORIES:
        filled = sheet[c] != ""
        auto = sheet["auto_labels"].map(lambda s, c=c: c in s.split(","))
        if bool((filled & ~auto).any()):
            return True
    return False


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
    from ..config import get_profile
    from ..data.loading import load_scenes
    from ..data.prepare import ensure_dataset
    from ..experiments import RunSpec
    from ..paths import resolve

    prof = get_profile(profile) if isinstance(profile, str) else profile   # a Profile keeps its data_root
    profile = prof.name
    run_seed = prof.seeds[0] if run_seed is None else run_seed
    run_dir = resolve(results_dir) / RunSpec("crt", "g", run_seed).run_id(profile)
    scenes = load_scenes(ensure_dataset(prof.data, progress=False), "validation")
    sheet = error_sheet(run_dir, scenes, n=n, seed=seed)
    path, status = save_sheet(sheet, resolve(out_dir) / f"{profile}_sheet.csv")
    return read_sheet(path), path, status


def plot_counts(counts: pd.DataFrame, paper: dict[str, int] | None = None):
    """Bars of our counts per category beside the paper's (categories nobody annotated are left out)."""
    import matplotlib.pyplot as plt

    paper = paper if paper is not None else {"STE": 22, "MTE": 12, "DE": 0, "SE": 7, "O": 2}
    rows = counts[counts["category"].isin(CATEGORIES)]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(x - 0.2, [paper[c] for c in rows["category"]], 0.4, label="paper (of 100)", color="#999999")
    ours = [float(v) if v is not None and not pd.isna(v) else 0.0 for v in rows["count"]]
    bars = ax.bar(x + 0.2, ours, 0.4, label=f"ours (of {int(counts.iloc[-1]['annotated'])})", color="#3b7dd8")
    for b, v in zip(bars, rows["count"]):
        if v is None or pd.isna(v):
            ax.annotate("not\nannotated", (b.get_x() + b.get_width() / 2, 0.2), ha="center", fontsize=7)
    ax.set_xticks(x, list(rows["category"]))
    ax.set_ylabel("errors")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

"""Mean opinion score tooling: a blinded, shuffled rating sheet with a hidden key, and its analysis.

The paper (section V-C) had people rate the reference, ABEN and CRT sentences on a 1-5 scale: reference
3.8 ± 1.2, ABEN 1.2 ± 0.4, CRT 2.6 ± 1.5, CRT vs ABEN p = 8.8e-35.

- :func:`mos_sheet` samples ``n`` test (image, object) items (``numpy.random.default_rng(seed)``), takes one
  reference instruction per item (seeded), the ABEN and the CRT sentence, and shuffles all 3n rows together.
  Raters see only anonymous ``row_id``/``item_id``, the image, the target box, the requested destination and the
  sentence, with an empty ``rating`` column; which system wrote a row is in the separate **key** file.
- Raters fill ``rating`` with an integer 1-5 (several raters: stack their copies and add a ``rater`` column).
- :func:`analyse_mos` joins ratings and key and analyses them by items (:mod:`crt_core.evaluation.rating_study`):
  per system the mean ± sample std (ddof = 1) of all ratings, as the paper reports it, with a 95% bootstrap
  interval that resamples items; CRT against ABEN by the two-sided **Wilcoxon signed-rank test over items** on
  the per-item mean ratings (over raters), with the matched-pairs rank-biserial correlation (Kerby 2014) as the
  effect size; and Krippendorff's alpha (ordinal) for the raters' agreement.

**Why items.** Every rater rated CRT's and ABEN's sentence for the same item, so the data are paired; ordinal 1-5
scores suit a rank test, and pairing removes how hard an item is. The five ratings of one item are not five
independent observations, so the test runs over items, never over rater × item pairs. With one rater the two
coincide. The paper does not say which test gave its p; ours is stated wherever it is reported.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from crt_core.config import get_profile
from crt_core.data.loading import load_scenes
from crt_core.data.prepare import ensure_dataset
from crt_core.data.records import DEST_NAMES, Scene, ref_key
from crt_core.evaluation.rating_study import item_means, paired_item_test, rater_agreement, system_summary
from crt_core.experiments.grid import RunSpec
from crt_core.paths import resolve
from crt_core.report.human.error_analysis import read_predictions

SYSTEMS = ("reference", "aben", "crt")
SHEET_COLUMNS = ("row_id", "item_id", "image", "target_box", "destination", "sentence", "rating")
KEY_COLUMNS = ("row_id", "item_id", "key", "system")


def _one_reference(value: str | Sequence[str], rng: np.random.Generator, key: str) -> str:
    if isinstance(value, str):
        return value
    if not value:
        raise ValueError(f"reference for {key!r}: empty list")
    return str(value[int(rng.integers(len(value)))])


def mos_sheet(reference: Mapping[str, str | Sequence[str]], aben_predictions: Mapping[str, str],
              crt_predictions: Mapping[str, str], scenes: Sequence[Scene], n: int = 50, seed: int = 0
              ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(rating sheet, hidden key) for ``n`` items present in all three inputs. ``reference`` maps a ref_key to
    one sentence or to all its instructions (one is drawn, seeded)."""
    objects = {ref_key(s.image_file, i): (s, o) for s in scenes for i, o in enumerate(s.objects)}
    common = sorted(set(reference) & set(aben_predictions) & set(crt_predictions) & set(objects))
    if not common:
        raise ValueError("no (image, object) key is in the references, both systems' predictions and the scenes")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    rng = np.random.default_rng(seed)
    items = [common[i] for i in sorted(rng.choice(len(common), size=min(n, len(common)), replace=False))]
    rows = []
    for k, key in enumerate(items, 1):
        scene, obj = objects[key]
        b = obj.bbox
        sentences = {"reference": _one_reference(reference[key], rng, key), "aben": aben_predictions[key],
                     "crt": crt_predictions[key]}
        for system in SYSTEMS:
            rows.append({"item_id": f"item{k:03d}", "image": scene.image_file,
                         "target_box": f"x={b.x:.0f} y={b.y:.0f} w={b.width:.0f} h={b.height:.0f}",
                         "destination": DEST_NAMES[obj.dest_box], "sentence": sentences[system],
                         "rating": "", "key": key, "system": system})
    table = pd.DataFrame(rows).iloc[rng.permutation(len(rows))].reset_index(drop=True)
    table.insert(0, "row_id", [f"r{i:04d}" for i in range(1, len(table) + 1)])
    return table[list(SHEET_COLUMNS)].copy(), table[list(KEY_COLUMNS)].copy()


def write_mos_files(sheet: pd.DataFrame, key: pd.DataFrame, out_dir: str | Path, profile: str,
                    overwrite: bool = False) -> dict[str, Path]:
    """``<profile>_sheet.csv`` (for raters) and ``<profile>_key.csv`` (keep hidden) in ``out_dir``. Filled-in
    ratings go to ``<profile>_ratings.csv``, which this never writes; while that file exists the key it belongs
    to is not replaced (FileExistsError) unless ``overwrite``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"sheet": out / f"{profile}_sheet.csv", "key": out / f"{profile}_key.csv",
             "ratings": out / f"{profile}_ratings.csv"}
    if paths["ratings"].is_file() and paths["key"].is_file() and not overwrite:
        raise FileExistsError(f"{paths['ratings']}: ratings exist for the current key {paths['key'].name}; "
                              "not replacing it (pass overwrite=True to start a new rating round)")
    sheet.to_csv(paths["sheet"], index=False)
    key.to_csv(paths["key"], index=False)
    return paths


def read_csv_columns(path: str | Path, required: Sequence[str]) -> pd.DataFrame:
    """A CSV sheet as strings; FileNotFoundError when absent, ValueError naming the missing ``required`` columns."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found")
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: line 1: missing column(s) {missing}")
    return table


def parse_ratings(path: str | Path) -> pd.DataFrame:
    """The ratings CSV with ``rating`` as float (NaN = not rated yet). Anything but an integer 1-5 or empty
    raises, naming the file, line and field."""
    table = read_csv_columns(path, ("row_id", "rating"))
    values = []
    for i, raw in enumerate(table["rating"]):
        text = raw.strip()
        if text == "":
            values.append(float("nan"))
            continue
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        if not (v in (1.0, 2.0, 3.0, 4.0, 5.0)):
            raise ValueError(f"{path}: line {i + 2}: field 'rating': expected an integer 1-5 or empty, got {raw!r}")
        values.append(v)
    table["rating"] = values
    if "rater" not in table.columns:
        table["rater"] = "rater1"
    return table


def ratings_collected(path: str | Path) -> bool:
    """Whether a ratings CSV holds at least one rating."""
    return bool(parse_ratings(path)["rating"].notna().any())


def analyse_mos(ratings_csv: str | Path, key_csv: str | Path, n_boot: int = 2000) -> dict[str, Any]:
    """Join the ratings with the hidden key and analyse them by items (:mod:`crt_core.evaluation.rating_study`).

    Returns ``systems`` {system: {mean, std, n, items, low, high}} (mean ± sample std of the ratings, the paper's
    form, and a 95% bootstrap interval over items), ``test`` (CRT vs ABEN over per-item means,
    :func:`~crt_core.evaluation.rating_study.paired_item_test`), ``agreement`` (Krippendorff's alpha),
    ``raters``, ``items`` (rated), ``unrated`` (rows still empty, reported, not silently dropped) and ``table``,
    a DataFrame of system, mean, std, n, low, high."""
    ratings = parse_ratings(ratings_csv)
    key = read_csv_columns(key_csv, KEY_COLUMNS)
    bad_systems = sorted(set(key["system"]) - set(SYSTEMS))
    if bad_systems:
        raise ValueError(f"{key_csv}: field 'system': unknown system(s) {bad_systems}; expected {SYSTEMS}")
    known = set(key["row_id"])
    for i, row_id in enumerate(ratings["row_id"]):
        if row_id not in known:
            raise ValueError(f"{ratings_csv}: line {i + 2}: field 'row_id': {row_id!r} is not in {key_csv}")
    joined = ratings[["row_id", "rater", "rating"]].merge(key[list(KEY_COLUMNS)], on="row_id", how="left")
    unrated = int(joined["rating"].isna().sum())
    rated = joined[joined["rating"].notna()]
    systems = system_summary(rated, SYSTEMS, n_boot=n_boot)
    test = paired_item_test(item_means(rated), "crt", "aben", n_boot=n_boot)
    table = pd.DataFrame([{"system": s, **{k: systems[s][k] for k in ("mean", "std", "n", "low", "high")}}
                          for s in SYSTEMS if s in systems])
    return {"systems": systems, "test": test, "agreement": rater_agreement(rated),
            "raters": int(rated["rater"].nunique()), "items": int(rated["item_id"].nunique()),
            "unrated": unrated, "table": table}


def make_mos_sheet(profile: Any, results_dir: str | Path = "results/runs", out_dir: str | Path = "results/mos",
                   n: int = 50, seed: int = 0, run_seed: int | None = None
                   ) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, Path]]:
    """The blinded sheet of the profile's test split: references, the ABEN and the CRT (all streams) run of
    ``run_seed`` (default: the profile's first seed); written with :func:`write_mos_files`."""

    prof = get_profile(profile) if isinstance(profile, str) else profile   # a Profile keeps its data_root
    profile = prof.name
    run_seed = prof.seeds[0] if run_seed is None else run_seed
    runs = resolve(results_dir)
    scenes = load_scenes(ensure_dataset(prof.data, progress=False), "validation")
    refs = {ref_key(s.image_file, i): list(o.instructions) for s in scenes for i, o in enumerate(s.objects)}
    aben = read_predictions(runs / RunSpec("aben", "g", run_seed).run_id(profile))
    crt = read_predictions(runs / RunSpec("crt", "g", run_seed).run_id(profile))
    sheet, key = mos_sheet(refs, aben, crt, scenes, n=n, seed=seed)
    return sheet, key, write_mos_files(sheet, key, resolve(out_dir), profile)

"""Simulated raters for a MOS study: CSVs in the exact form the rating page exports, with known effects.

A check of the import and its statistics end to end (and a teaching aid): when the true system means are set,
the import must recover their order, and when raters share the items' difficulty their agreement must show it.
Nothing here is a result; a simulated sheet carries rater ids ``sim1``… and is never written to ``results/``.

The model of a rating (a standard crossed random-effects model for rating studies)::

    latent = system_mean[system] + item_effect[item] + rater_bias[rater] + noise
    rating = clip(round(latent), 1, 5)

with ``item_effect ~ N(0, item_sd²)``, ``rater_bias ~ N(0, rater_sd²)`` and ``noise ~ N(0, noise_sd²)``, all
drawn from ``numpy.random.default_rng(seed)``.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from crt_core.report.human.human_pages import KEY_FILE, STUDY_FILE

# roughly the paper's MOS (reference 3.8, ABEN 1.2, CRT 2.6; section V-C)
PAPER_LIKE_MEANS = {"reference": 3.8, "aben": 1.2, "crt": 2.6}


def simulate_mos_sheets(study_dir: str | Path, out_dir: str | Path, n_raters: int = 5,
                        system_means: Mapping[str, float] = PAPER_LIKE_MEANS, item_sd: float = 0.6,
                        rater_sd: float = 0.3, noise_sd: float = 0.6, seed: int = 0) -> list[Path]:
    """One CSV per simulated rater (``out_dir/mos_sim<k>.csv``) for the MOS study in ``study_dir`` (its
    ``study.json`` and hidden ``key.csv``); returns their paths."""
    folder = Path(study_dir)
    study = json.loads((folder / STUDY_FILE).read_text(encoding="utf-8"))
    if study.get("kind") != "mos":
        raise ValueError(f"{folder / STUDY_FILE}: field 'kind': {study.get('kind')!r} is not a MOS study")
    key = pd.read_csv(folder / KEY_FILE, dtype=str, keep_default_na=False)
    unknown = sorted(set(key["system"]) - set(system_means))
    if unknown:
        raise ValueError(f"system_means: no mean for system(s) {unknown} of {folder / KEY_FILE}")
    rng = np.random.default_rng(seed)
    items = sorted(set(key["item_id"]))
    item_effect = dict(zip(items, rng.normal(0.0, item_sd, len(items))))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(1, n_raters + 1):
        bias = rng.normal(0.0, rater_sd)
        latent = (key["system"].map(system_means).to_numpy(dtype=float) + key["item_id"].map(item_effect).to_numpy()
                  + bias + rng.normal(0.0, noise_sd, len(key)))                               # (rows,)
        rating = np.clip(np.rint(latent), 1, 5).astype(int)
        sheet = pd.DataFrame({"study": study["id"], "rater": f"sim{k}", "row_id": key["row_id"],
                              "item_id": key["item_id"], "rating": rating})
        path = out / f"mos_sim{k}.csv"
        sheet.to_csv(path, index=False)
        paths.append(path)
    return paths

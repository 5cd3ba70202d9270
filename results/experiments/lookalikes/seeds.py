# Frozen record: kept to show how the results beside it were made (last changed at commit 64aab5e). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: a variant against the faithful CRT (g) over seeds, from the versus_faithful_<PREFIX>
_seed<k>.json files here (each written by versus_faithful.py with the per-target values). Unique identification
of look-alike targets and per-object CIDEr-D are the mean over seeds of each side, with a paired image bootstrap
interval that resamples the same images for every run of both sides (crt_core.evaluation.bootstrap.
paired_seeds_bootstrap, 2,000 draws, seed 0); the corpus metrics and shares are per-seed values and their mean.
Writes seeds_<PREFIX>.json. From the repository root:
    .venv/bin/python results/experiments/lookalikes/seeds.py PREFIX
"""
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from crt_core.evaluation.bootstrap import paired_seeds_bootstrap

HERE = Path(__file__).parent
prefix = sys.argv[1]
paths = sorted(HERE.glob(f"versus_faithful_{prefix}_seed*.json"))
if len(paths) < 2:
    raise SystemExit(f"need at least two versus_faithful_{prefix}_seed*.json files, found {len(paths)}")
runs = [json.loads(p.read_text()) for p in paths]
missing = [p.name for p, r in zip(paths, runs) if "per_target" not in r]
if missing:
    raise SystemExit(f"{missing}: no per_target values (written by an older versus_faithful.py); rerun it")


def with_count(values: dict) -> dict:
    """{key: value} → {key: [value, 1]}, so the bootstrap statistic is a mean over the keys present."""
    return {k: np.array([float(v), 1.0]) for k, v in values.items()}


def mean_of(summed: np.ndarray) -> np.ndarray:
    return summed[..., 0] / summed[..., 1]


out = {"prefix": prefix, "files": [p.name for p in paths], "seeds": len(runs)}
for name, field in (("unique_id", "hits"), ("cider", "cider")):
    out[f"{name}_diff"] = paired_seeds_bootstrap([with_count(r["per_target"]["variant"][field]) for r in runs],
                                                 [with_count(r["per_target"]["faithful"][field]) for r in runs],
                                                 mean_of)
per_seed = {}
for side in ("variant", "faithful"):
    rows = [{"BLEU4": r[side]["metrics"]["BLEU4"], "CIDEr-D": r[side]["metrics"]["CIDEr-D"],
             "unique_id_share": r[side]["unique_id_share"],
             "spatial_share_lookalike": r[side]["spatial_share_lookalike"],
             "spatial_share_other": r[side]["spatial_share_other"],
             "spatial_true_share": r[side]["spatial_true_share"], "plan_threshold": r[side]["plan_threshold"]}
            for r in runs]
    per_seed[side] = rows
    out[side] = {k: (statistics.mean(row[k] for row in rows) if all(row[k] is not None for row in rows) else None)
                 for k in rows[0]}
    out[side]["BLEU4_sd"] = statistics.stdev(row["BLEU4"] for row in rows)
    out[side]["spatial_ratio"] = (out[side]["spatial_share_lookalike"] / out[side]["spatial_share_other"]
                                  if out[side]["spatial_share_other"] else None)
out["per_seed"] = per_seed
(HERE / f"seeds_{prefix}.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
print(json.dumps({k: out[k] for k in ("unique_id_diff", "cider_diff")}, indent=1))
print(json.dumps({"variant": out["variant"], "faithful": out["faithful"]}, indent=1))

# Frozen record: kept to show how the results beside it were made (last changed at commit f7fd112). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, its done-when on the committed runs: variant best against the faithful CRT (g), both as the main job
wrote them (``results/runs/default_crt-best_g_s{0,1,2}`` and ``default_crt_g_s{0,1,2}``). Nothing is retrained or
decoded: the runs' own ``predictions.jsonl`` and ``metrics.json`` are read.

- BLEU-4, CIDEr-D and unique identification of look-alike test targets: 3-seed paired image bootstrap (2,000
  draws), as the claims table computes them (``paired_seeds_bootstrap``, ``identification_hits``);
- per seed, from each run's ``metrics.json``: spatial true, the spatial shares on look-alikes and others and
  their ratio, and the measured seconds of the run (``stage_timing.json``).

From the repository root, after ``make paper``:
    .venv/bin/python results/experiments/lookalikes/committed_versus_faithful.py \\
        results/experiments/lookalikes/committed_versus_faithful.json
``--data DIR`` names the synthetic dataset folder (default: the default profile's, made when absent).
"""
import argparse
import json
from pathlib import Path

import numpy as np

from crt_core.config import get_profile
from crt_core.data.loading import load_scenes
from crt_core.data.prepare import ensure_dataset
from crt_core.evaluation.bootstrap import paired_seeds_bootstrap
from crt_core.evaluation.identification import identification_hits
from crt_core.evaluation.object_scores import metric_statistic, object_vectors, run_object_scores
from crt_core.report.error_analysis import read_predictions

SEEDS = (0, 1, 2)
PER_RUN = ("unique_id_share", "spatial_share_lookalike", "spatial_share_other", "spatial_ratio",
           "spatial_true_share", "BLEU4", "CIDEr-D", "best_epoch", "train_seconds")


def run_row(run_dir: Path) -> dict:
    metrics = json.loads((run_dir / "metrics.json").read_text())
    timing = json.loads((run_dir / "stage_timing.json").read_text())
    return {**{k: metrics.get(k) for k in PER_RUN}, "run_seconds": timing["seconds"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--runs", type=Path, default=Path("results/runs"))
    ap.add_argument("--data", type=Path, default=None)
    args = ap.parse_args()
    data_dir = args.data or ensure_dataset(get_profile("default").data, progress=False)
    scenes = load_scenes(data_dir, "validation", decode_images=False)   # PFN-PIC's en.validation is the test split
    sides = {"variant best": [args.runs / f"default_crt-best_g_s{s}" for s in SEEDS],
             "faithful CRT (g)": [args.runs / f"default_crt_g_s{s}" for s in SEEDS]}
    result = {"runs_dir": str(args.runs), "runs": {n: {d.name: run_row(d) for d in ds} for n, ds in sides.items()}}
    scores = {n: [run_object_scores(d, write=False) for d in ds] for n, ds in sides.items()}
    a, b = scores["variant best"], scores["faithful CRT (g)"]
    cmp = {m: paired_seeds_bootstrap([object_vectors(s, m) for s in a], [object_vectors(s, m) for s in b],
                                     metric_statistic(m)) for m in ("BLEU4", "CIDEr-D")}
    hits = {n: [{k: np.array([v, 1.0]) for k, v in identification_hits(read_predictions(d), scenes).items()}
                for d in ds] for n, ds in sides.items()}
    cmp["unique_id"] = paired_seeds_bootstrap(hits["variant best"], hits["faithful CRT (g)"],
                                              lambda s: s[..., 0] / s[..., 1])
    result["variant best vs faithful CRT (g)"] = cmp
    args.out.write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(json.dumps(cmp, indent=1, default=float))
    for n, rows in result["runs"].items():
        for run, r in rows.items():
            print(n, run, {k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()})


if __name__ == "__main__":
    main()

# Frozen record: kept to show how the results beside it were made (last changed at commit babfdb2). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: listener reranking of the variant best (default profile, seeds 0-2), with the
library's plan-aware candidates (crt_core.decoding.rerank.restrict_to_plan: only the candidates whose text label
agrees with the model's spatial plan compete). K and λ are chosen on valid as the main job chooses them for CRT
(g) and ABEN (crt_core.experiments.rerank_runs.rerank_run: K beams + 10 nucleus samples, the reranking listener,
seed 1, train split only); the test comparison's "plain beam" is the run's own decoding. Needs the three runs'
best.pt (train them with `crt grid --profile default --method crt --condition g --variant best`). Writes
best_rerank_plan_aware.json here. From the repository root:
    .venv/bin/python results/experiments/lookalikes/rerank_best.py
"""
import json
import time
from pathlib import Path

import torch

from crt_core.experiments.augmentation_study import study_settings
from crt_core.experiments.listener_runs import load_or_train_listener
from crt_core.experiments.notebook_params import notebook_profile
from crt_core.experiments.rerank_runs import load_or_train_rerank_listener, rerank_grid
from crt_core.training import prepare_run_data

HERE = Path(__file__).parent
RUNS = [f"default_crt-best_g_s{s}" for s in (0, 1, 2)]
FIELDS = ("BLEU4", "CIDEr-D", "unique_id_share", "spatial_share_lookalike", "spatial_share_other",
          "spatial_true_share", "description_fits_lookalike", "slowdown")

if __name__ == "__main__":
    torch.set_num_threads(1)
    t0 = time.time()
    profile, _ = notebook_profile("default")
    settings = study_settings("default")
    data = prepare_run_data(profile, progress=False)
    evaluation = load_or_train_listener(profile, data, settings["listener"])
    reranking = load_or_train_rerank_listener(profile, data, settings["listener"])
    rerank_grid(profile, data, RUNS, "results/runs", reranking, evaluation, workers=2)
    out = {"runs": {}, "seconds": None}
    for run_id in RUNS:
        m = json.loads(Path(f"results/runs/{run_id}/rerank/metrics.json").read_text())
        gain = m["unique_identification_gain"]
        out["runs"][run_id] = {**{k: m.get(k) for k in FIELDS}, "K": m["rerank"]["rerank_candidates"],
                               "lambda": m["rerank"]["rerank_lambda"], "plain": m["plain"],
                               "plain_unique_id_share": gain["plain_share"], "unique_id_gain": gain["diff"],
                               "unique_id_gain_ci95": gain["ci95"], "valid_grid": m["valid_grid"]}
        print(run_id, {k: v for k, v in out["runs"][run_id].items() if k != "valid_grid"}, flush=True)
    out["seconds"] = round(time.time() - t0, 1)
    (HERE / "best_rerank_plan_aware.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"took {out['seconds']} s")

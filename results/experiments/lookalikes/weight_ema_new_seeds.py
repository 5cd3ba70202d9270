# Frozen record: kept to show how the results beside it were made (last changed at commit 63d0389). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment on seeds the choice never saw: variant best with and without train.weight_ema=0.999
(trained by `crt train --profile default --variant best [--set train.weight_ema=0.999] --seed S`), each best.pt
decoded on valid and test as a run decodes; per seed the test metrics and the diagnostics, and over the seeds the
paired image bootstrap (2,000 draws, 95%) of the moving-average runs minus the plain ones. From the repository
root, with the run folders as pairs EMA_RUN:PLAIN_RUN:
    .venv/bin/python results/experiments/lookalikes/weight_ema_new_seeds.py \\
        results/experiments/lookalikes/weight_ema_new_seeds.json my_runs/ema_s3:my_runs/plain_s3 ...
"""
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from crt_core.config import get_profile
from crt_core.evaluation.bootstrap import paired_seeds_bootstrap
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.evaluation.identification import identification_scores, identifies_target
from crt_core.evaluation.object_scores import metric_statistic, object_vectors, run_object_scores
from crt_core.evaluation.predictions import write_predictions
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.training import prepare_run_data
from crt_core.training.evaluate import evaluate_run

if __name__ == "__main__":
    torch.set_num_threads(1)
    out_file, pairs = Path(sys.argv[1]), [p.split(":") for p in sys.argv[2:]]
    data = prepare_run_data(get_profile("default"), progress=False)
    tmp = Path(tempfile.mkdtemp())
    looks = {f"{s.image_file}#{i}": (s, i) for s in data.test for i, o in enumerate(s.objects)
             if (synthetic_meta(o.extra) or {}).get("ambiguous")}
    result, dirs = {"runs": {}}, {"ema": [], "plain": []}
    for pair_index, pair in enumerate(pairs):
        for side, run in zip(("ema", "plain"), map(Path, pair)):
            row = {}
            for split in ("valid", "test"):
                ev = evaluate_run(run, split, data, write=False)
                row[split] = {"CIDEr-D": ev["metrics"]["CIDEr-D"], "BLEU4": ev["metrics"]["BLEU4"]}
            dis = disambiguation_scores(ev["predictions"], data.test)
            row["test"].update(unique_id=identification_scores(ev["predictions"], data.test)["unique_id_share"],
                               spatial_look=dis["spatial_share_lookalike"], spatial_other=dis["spatial_share_other"],
                               spatial_true=dis["spatial_true_share"])
            d = tmp / f"{side}{pair_index}"
            d.mkdir()
            write_predictions(d / "predictions.jsonl", ev["predictions"], data.test)
            dirs[side].append(d)
            result["runs"][f"{side} {run.name}"] = row
            print(side, run.name, row, flush=True)

    def hits(d):
        preds = {json.loads(line)["key"]: json.loads(line)["prediction"]
                 for line in (d / "predictions.jsonl").read_text().splitlines() if line.strip()}
        return {k: np.array([100.0 * bool(identifies_target(preds[k], *looks[k])), 1.0]) for k in looks}

    scores = {d: run_object_scores(d, write=False) for d in dirs["ema"] + dirs["plain"]}
    cmp = {m: paired_seeds_bootstrap([object_vectors(scores[d], m) for d in dirs["ema"]],
                                     [object_vectors(scores[d], m) for d in dirs["plain"]], metric_statistic(m))
           for m in ("BLEU4", "CIDEr-D")}
    cmp["unique_id"] = paired_seeds_bootstrap([hits(d) for d in dirs["ema"]], [hits(d) for d in dirs["plain"]],
                                              lambda s: s[..., 0] / s[..., 1])
    result["ema minus plain"] = cmp
    print(json.dumps(cmp, default=float))
    out_file.write_text(json.dumps(result, indent=1, default=float) + "\n")

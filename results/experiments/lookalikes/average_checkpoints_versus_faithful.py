# Frozen record: kept to show how the results beside it were made (last changed at commit 3adb80f). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment, after average_checkpoints.py: the variant best with the checkpoint the training
loop's rule would keep (average_checkpoints_greedy_valid.json: best.pt or the best/last average, per seed) against
the faithful CRT (g), on the test split: BLEU-4, CIDEr-D and unique identification of look-alikes, each as the
mean over seeds with a paired image bootstrap (crt_core.evaluation.bootstrap.paired_seeds_bootstrap, 2,000 draws,
the claims table's statistics). Needs the runs' best.pt and last.pt. Writes average_checkpoints_versus_faithful.json.
From the repository root: .venv/bin/python results/experiments/lookalikes/average_checkpoints_versus_faithful.py
"""
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from crt_core.config import get_profile
from crt_core.evaluation.bootstrap import paired_seeds_bootstrap
from crt_core.evaluation.identification import identifies_target
from crt_core.evaluation.object_scores import metric_statistic, object_vectors, run_object_scores
from crt_core.evaluation.predictions import write_predictions
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.training import prepare_run_data
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.evaluate import evaluate_run, load_run_model
from crt_core.training.labelled_batches import plan_threshold_on_valid
from crt_core.training.weight_average import average_states

HERE = Path(__file__).parent

if __name__ == "__main__":
    torch.set_num_threads(1)
    data = prepare_run_data(get_profile("default"), progress=False)
    chosen = {k: v["chosen_by_the_loops_rule"]
              for k, v in json.loads((HERE / "average_checkpoints_greedy_valid.json").read_text()).items()}
    tmp = Path(tempfile.mkdtemp())
    variant_dirs = []
    for run_id, pick in sorted(chosen.items()):
        run = Path("results/runs") / run_id
        out = tmp / run_id
        out.mkdir()
        if pick == "best":
            shutil.copy(run / "predictions.jsonl", out / "predictions.jsonl")
        else:
            best, last = load_checkpoint(run / "best.pt"), load_checkpoint(run / "last.pt")
            payload = {k: v for k, v in best.items() if k != "format"}
            payload["model"] = average_states(best["model"], last["model"])
            save_checkpoint(out / "average.pt", payload)
            model, _, _ = load_run_model(out / "average.pt")
            payload["config"]["model"]["plan_threshold"] = plan_threshold_on_valid(model, data.store, data.valid)["threshold"]
            save_checkpoint(out / "average.pt", payload)
            r = evaluate_run(out, "test", data, checkpoint="average.pt", write=False)
            write_predictions(out / "predictions.jsonl", r["predictions"], data.test)
        variant_dirs.append(out)
    faithful_dirs = [Path("results/runs") / f"default_crt_g_s{s}" for s in (0, 1, 2)]
    scores = {d: run_object_scores(d, write=False) for d in variant_dirs + faithful_dirs}
    result = {"chosen": chosen}
    for metric in ("BLEU4", "CIDEr-D"):
        result[metric] = paired_seeds_bootstrap([object_vectors(scores[d], metric) for d in variant_dirs],
                                                [object_vectors(scores[d], metric) for d in faithful_dirs],
                                                metric_statistic(metric))
    looks = {f"{s.image_file}#{i}": (s, i) for s in data.test for i, o in enumerate(s.objects)
             if (synthetic_meta(o.extra) or {}).get("ambiguous")}

    def hits(d):
        preds = {json.loads(line)["key"]: json.loads(line)["prediction"]
                 for line in (d / "predictions.jsonl").read_text().splitlines() if line.strip()}
        return {k: np.array([100.0 * bool(identifies_target(preds[k], *looks[k])), 1.0]) for k in looks}

    result["unique_id"] = paired_seeds_bootstrap([hits(d) for d in variant_dirs], [hits(d) for d in faithful_dirs],
                                                 lambda s: s[..., 0] / s[..., 1])
    (HERE / "average_checkpoints_versus_faithful.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(json.dumps(result, indent=1, default=float))
    shutil.rmtree(tmp)

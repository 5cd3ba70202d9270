# Frozen record: kept to show how the results beside it were made (last changed at commit 3adb80f). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: does averaging the weights of a run's best.pt and last.pt (its final state)
steady the variant best, whose test identification swings by about 10 points between neighbouring
checkpoints? Per seed: the average's plan threshold is re-chosen on valid
(crt_core.training.labelled_batches.plan_threshold_on_valid, as a run calibrates its best.pt), then valid and
test are decoded as the run decodes them (crt_core.training.evaluate.evaluate_run, plan-consistent beam search)
for best.pt and for the average; the choice between them would be made on valid CIDEr-D (the runs' selection
metric), never on identification. Needs the runs' best.pt and last.pt. Writes average_checkpoints.json here.
From the repository root: .venv/bin/python results/experiments/lookalikes/average_checkpoints.py
"""
import json
import time
from pathlib import Path

import torch

from crt_core.config import get_profile
from crt_core.evaluation.identification import identification_scores
from crt_core.training import prepare_run_data
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.evaluate import evaluate_run, load_run_model
from crt_core.training.labelled_batches import plan_threshold_on_valid
from crt_core.training.weight_average import average_states

HERE = Path(__file__).parent
AVERAGE = "average_best_last.pt"

if __name__ == "__main__":
    torch.set_num_threads(1)
    t0 = time.time()
    data = prepare_run_data(get_profile("default"), progress=False)
    out = {}
    for seed in (0, 1, 2):
        run = Path(f"results/runs/default_crt-best_g_s{seed}")
        best, last = load_checkpoint(run / "best.pt"), load_checkpoint(run / "last.pt")
        avg = average_states(best["model"], last["model"])
        payload = {k: v for k, v in best.items() if k != "format"}
        payload["model"] = avg
        save_checkpoint(run / AVERAGE, payload)
        model, _, _ = load_run_model(run / AVERAGE)
        payload["config"]["model"]["plan_threshold"] = plan_threshold_on_valid(model, data.store, data.valid)["threshold"]
        save_checkpoint(run / AVERAGE, payload)
        row = {"best_step": best["step"], "last_step": last["run_state"]["step"]}
        for name in ("best.pt", AVERAGE):
            for split in ("valid", "test"):
                r = evaluate_run(run, split, data, checkpoint=name, write=False)
                ident = identification_scores(r["predictions"], data.scenes(split))
                row[f"{name}:{split}"] = {"CIDEr-D": r["metrics"]["CIDEr-D"], "BLEU4": r["metrics"]["BLEU4"],
                                          "unique_id_share": ident["unique_id_share"] if ident else None}
        (run / AVERAGE).unlink()
        out[run.name] = row
        print(run.name, row, flush=True)
    (HERE / "average_checkpoints.json").write_text(json.dumps({"runs": out, "seconds": round(time.time() - t0, 1)},
                                                              indent=1) + "\n")

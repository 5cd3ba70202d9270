# Frozen record: kept to show how the results beside it were made (last changed at commit 3adb80f). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment, beside average_checkpoints.py: the training loop's own selection rule (greedy valid
decoding scored by crt_core.evaluation.metrics.fast_cider_d, crt_core.training.loop.Trainer.validate) applied to
best.pt and to the average of best.pt and last.pt, both decoded with best.pt's calibrated plan threshold (the loop itself scores before calibrating, at the training-time threshold). Writes
average_checkpoints_greedy_valid.json here. From the repository root:
    .venv/bin/python results/experiments/lookalikes/average_checkpoints_greedy_valid.py
"""
import json
from pathlib import Path

HERE = Path(__file__).parent
import torch
from crt_core.config import get_profile
from crt_core.data.splits import references_of
from crt_core.evaluation.metrics import fast_cider_d
from crt_core.training import object_queries, prepare_run_data
from crt_core.training.checkpoint import load_checkpoint
from crt_core.training.evaluate import load_run_model
from crt_core.training.validation import generate_sentences
from crt_core.training.weight_average import average_states

if __name__ == "__main__":
    torch.set_num_threads(1)
    p = get_profile("default")
    data = prepare_run_data(p, progress=False)
    q, refs = object_queries(data.valid), references_of(data.valid)
    rows = {}
    for seed in (0, 1, 2):
        run = Path(f"results/runs/default_crt-best_g_s{seed}")
        model, prof, best = load_run_model(run / "best.pt")
        last = load_checkpoint(run / "last.pt")
        out = {}
        for name in ("best", "average"):
            if name == "average":
                model.load_state_dict(average_states(best["model"], last["model"]))
            c = generate_sentences(model, data.store, data.vocab, q, prof.decode, torch.device("cpu"), beam=False)
            out[name] = fast_cider_d(c, {k: refs[k] for k in c})["CIDEr-D"]
        rows[run.name] = {"valid_greedy_CIDEr-D": out, "stored_best_value": best["value"],
                          "chosen_by_the_loops_rule": max(out, key=out.get)}
        print(run.name, rows[run.name], flush=True)
    (HERE / "average_checkpoints_greedy_valid.json").write_text(json.dumps(rows, indent=1) + "\n")

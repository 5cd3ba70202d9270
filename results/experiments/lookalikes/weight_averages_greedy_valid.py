# Frozen record: kept to show how the results beside it were made (last changed at commit cb9da84). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment, after weight_averages_train.py: the training loop's selection rule (greedy valid
decoding, fast CIDEr-D, at the training-time plan threshold) applied to best.pt, ema.pt and swa.pt of each run
folder given; which one the rule would keep. From the repository root:
    .venv/bin/python results/experiments/lookalikes/weight_averages_greedy_valid.py \
        results/experiments/lookalikes/weight_averages_greedy_valid.json my_runs/averages/avg_s{0,1,2}
"""
import json, sys, tempfile
from pathlib import Path
import torch
from crt_core.config import get_profile
from crt_core.data.splits import references_of
from crt_core.evaluation.metrics import fast_cider_d
from crt_core.experiments.variants import variant_profile
from crt_core.training import object_queries, prepare_run_data
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.evaluate import load_run_model
from crt_core.training.validation import generate_sentences

if __name__ == "__main__":
    torch.set_num_threads(1)
    tau = variant_profile(get_profile("default"), "best").model.plan_threshold
    data = prepare_run_data(get_profile("default"), progress=False)
    q, refs = object_queries(data.valid), references_of(data.valid)
    rows = {"training_time_plan_threshold": tau}
    tmp = Path(tempfile.mkdtemp())
    for run in map(Path, sys.argv[2:]):
        out = {}
        for name in ("best.pt", "ema.pt", "swa.pt"):
            ck = load_checkpoint(run / name)
            payload = {k: v for k, v in ck.items() if k != "format"}
            payload["config"]["model"]["plan_threshold"] = tau
            save_checkpoint(tmp / name, payload)
            model, prof, _ = load_run_model(tmp / name)
            c = generate_sentences(model, data.store, data.vocab, q, prof.decode, torch.device("cpu"), beam=False)
            out[name] = fast_cider_d(c, {k: refs[k] for k in c})["CIDEr-D"]
        rows[run.name] = {"valid_greedy_CIDEr-D": out, "picked": max(out, key=out.get)}
        print(run.name, rows[run.name], flush=True)
    Path(sys.argv[1]).write_text(json.dumps(rows, indent=1) + "\n")

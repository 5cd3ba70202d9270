# Frozen record: kept to show how the results beside it were made (last changed at commit a30929d). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 10 budget lever: ABEN trained on 4,000 samples (the paper's ABEN recipe, train.aben_max_samples) under the
default profile, beside the committed full-data ABEN runs. Run from a checkout that has the default data and
feature cache: `python aben_4000.py OUT_DIR SEED`. Writes OUT_DIR/aben4000_s<SEED>.json."""
import json
import sys
import time
from pathlib import Path

import torch

from crt_core.config import get_profile
from crt_core.evaluation.diagnostics import output_diagnostics
from crt_core.training import evaluate_run, prepare_run_data, train_run

out_dir, seed = Path(sys.argv[1]), int(sys.argv[2])
torch.set_num_threads(1)
profile = get_profile("default")
profile.train.aben_max_samples = 4000
data = prepare_run_data(profile)
run_dir = out_dir / f"aben4000_s{seed}"
t0 = time.perf_counter()
summary = train_run(profile, "aben", None, seed, run_dir, data=data, progress=False, device="cpu")
train_s = time.perf_counter() - t0
result = evaluate_run(run_dir, "test", data=data, device="cpu", write=False)
diag = output_diagnostics(result["predictions"])
record = {"seed": seed, "train_seconds": round(train_s, 1), "steps": summary["steps"],
          "train_samples": summary["train_samples"], "best_step": summary["best_step"],
          "best_epoch": summary["best_epoch"], "stop_reason": summary["stop_reason"],
          "validations": summary["validations"], "test_objects": diag["test_objects"],
          "distinct_sentences": diag["distinct_sentences"],
          "distinct_per_object": round(diag["distinct_per_object"], 1),
          "test_metrics": {k: result["metrics"][k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")}}
(out_dir / f"aben4000_s{seed}.json").write_text(json.dumps(record, indent=1) + "\n")
print(json.dumps(record))

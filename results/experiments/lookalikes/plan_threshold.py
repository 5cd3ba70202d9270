# Frozen record: kept to show how the results beside it were made (last changed at commit 237c712). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: the spatial plan's threshold chosen on the valid split, then beam output on test.

For RUN (a spatial-plan model): τ = plan_threshold_on_valid (the most balanced accuracy of the plan head on the
valid references' own text labels; the identification checker is not read), then beam search of the test split
as the profile decodes with model.plan_threshold = τ, scored like score_run.py's beam part. Writes
plan_threshold_<name>.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/plan_threshold.py RUN [name]
"""
import json
import sys
import time
from pathlib import Path

import torch

from crt_core.data.records import ref_key
from crt_core.evaluation.metrics import Scorer
from crt_core.experiments.grid import output_scores
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.labelled_batches import plan_threshold_on_valid
from crt_core.training.validation import generate_sentences, object_queries

HERE = Path(__file__).parent
run = Path(sys.argv[1])
name = sys.argv[2] if len(sys.argv) > 2 else run.name
model, profile, _ = load_run_model(run / "best.pt")
data = prepare_run_data(profile, progress=False)
t0 = time.perf_counter()
chosen = plan_threshold_on_valid(model, data.store, data.valid, rule="balanced")
out = {"run": str(run), "valid": chosen, "test": {}}
with Scorer(spice="off") as scorer:
    refs = {ref_key(s.image_file, i): o.instructions for s in data.test for i, o in enumerate(s.objects)}
    for tau in (0.5, chosen["threshold"]):
        model.plan.threshold = tau
        preds = generate_sentences(model, data.store, data.vocab, object_queries(data.test), profile.decode,
                                   torch.device("cpu"))
        m = scorer.score(preds, {k: refs[k] for k in preds})
        sc = output_scores(preds, data.test, scorer)
        out["test"][f"{tau:.4f}"] = {"metrics": {k: m[k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")},
                                     **{k: v for k, v in sc.items() if k.startswith(("unique_id", "spatial",
                                                                                     "description", "dest_acc"))}}
        r = out["test"][f"{tau:.4f}"]
        print(f"τ={tau:.3f}: CIDEr-D {r['metrics']['CIDEr-D']:.1f} BLEU4 {r['metrics']['BLEU4']:.1f} uid "
              f"{r['unique_id_share']:.1f} spatial {r['spatial_share_lookalike']:.1f} / {r['spatial_share_other']:.1f}"
              f" true {r['spatial_true_share']}", flush=True)
out["seconds"] = round(time.perf_counter() - t0, 1)
print(json.dumps(out["valid"]))
(HERE / f"plan_threshold_{name}.json").write_text(json.dumps(out, indent=1, default=float))

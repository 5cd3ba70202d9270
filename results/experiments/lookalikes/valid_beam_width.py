# Frozen record: kept to show how the results beside it were made (last changed at commit 1d66977). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: choose, on the VALID split, how many finished beams a spatial-plan model picks its
plan-consistent output from (training.validation.plan_consistent_beam_search). For each run and width: the share
of valid objects whose output's own text label (labelled_batches.plan_label, the training label; never the
identification checker) agrees with the model's plan, and valid CIDEr-D (fast_cider_d, the selection metric).
Writes valid_beam_width_<name>.json beside this script. From the repository root:
    .venv/bin/python results/experiments/lookalikes/valid_beam_width.py NAME RUN [RUN ...] --widths 3 8 16
"""
import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from crt_core.data.records import ref_key
from crt_core.evaluation.metrics import fast_cider_d
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data, store_batch
from crt_core.training.labelled_batches import plan_label
from crt_core.training.validation import generate_sentences, object_queries

HERE = Path(__file__).parent
parser = argparse.ArgumentParser()
parser.add_argument("name")
parser.add_argument("runs", nargs="+", type=Path)
parser.add_argument("--widths", nargs="+", type=int, default=[3, 5, 8, 12, 16, 24])
args = parser.parse_args()
out = {"runs": [r.name for r in args.runs], "widths": args.widths, "split": "valid", "rows": {}}
t0 = time.perf_counter()
for run in args.runs:
    model, profile, _ = load_run_model(run / "best.pt")
    data = prepare_run_data(profile, progress=False)
    queries = object_queries(data.valid)
    refs = {ref_key(s.image_file, i): o.instructions for s in data.valid for i, o in enumerate(s.objects)}
    with torch.no_grad():
        plans = {}
        for start in range(0, len(queries), 128):
            chunk = queries[start:start + 128]
            for q, p in zip(chunk, model.encode(store_batch(data.store, chunk, False))["plan"].tolist()):
                plans[q.ref_key] = int(p)
    for width in args.widths:
        t = time.perf_counter()
        preds = generate_sentences(model, data.store, data.vocab, queries,
                                   dataclasses.replace(profile.decode, beam_size=width), torch.device("cpu"))
        agree = [plan_label(preds[k]) == plans[k] for k in preds]
        planned = [k for k in preds if plans[k] == 1]
        row = {"plan_agreement": 100.0 * sum(agree) / len(agree),
               "planned_share": 100.0 * len(planned) / len(preds),
               "followed_when_planned": 100.0 * sum(plan_label(preds[k]) == 1 for k in planned) / max(1, len(planned)),
               "cider_d": fast_cider_d(preds, {k: refs[k] for k in preds})["CIDEr-D"],
               "decode_seconds": round(time.perf_counter() - t, 1)}
        out["rows"][f"{run.name}@{width}"] = row
        print(run.name, width, {k: round(v, 1) for k, v in row.items()}, flush=True)
out["seconds"] = round(time.perf_counter() - t0, 1)
(HERE / f"valid_beam_width_{args.name}.json").write_text(json.dumps(out, indent=1) + "\n")

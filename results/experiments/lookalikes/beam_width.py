# Frozen record: kept to show how the results beside it were made (last changed at commit 1d66977). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: how wide the plan-consistent beam must be. A spatial-plan model's output is the best
finished beam whose own text label agrees with its plan (training.validation.plan_consistent_beam_search); with
3 beams none agrees for many targets, so the plan is not followed. This decodes the test split of each run with
several beam widths (no retraining, each run's own best.pt and plan threshold) and scores identification of
look-alike targets, spatial shares, spatial truth and n-gram metrics. Writes beam_width_<name>.json beside this
script. From the repository root:
    .venv/bin/python results/experiments/lookalikes/beam_width.py NAME RUN [RUN ...] --widths 3 5 8
"""
import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from crt_core.data.records import ref_key
from crt_core.evaluation.identification import identification_hits
from crt_core.evaluation.metrics import Scorer
from crt_core.experiments.grid import output_scores
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.validation import generate_sentences, object_queries

HERE = Path(__file__).parent
parser = argparse.ArgumentParser()
parser.add_argument("name")
parser.add_argument("runs", nargs="+", type=Path)
parser.add_argument("--widths", nargs="+", type=int, default=[3, 5, 8])
parser.add_argument("--widen-to", type=int, default=None, help="decode.plan_widen_to with beam 3 instead of --widths")
args = parser.parse_args()
out = {"runs": [r.name for r in args.runs], "widths": args.widths, "rows": {}}
t0 = time.perf_counter()
with Scorer(spice="off") as scorer:
    for run in args.runs:
        model, profile, _ = load_run_model(run / "best.pt")
        data = prepare_run_data(profile, progress=False)
        refs = {ref_key(s.image_file, i): o.instructions for s in data.test for i, o in enumerate(s.objects)}
        settings = ([(w, None) for w in args.widths] if args.widen_to is None
                    else [(profile.decode.beam_size, args.widen_to)])
        for width, widen in settings:
            t = time.perf_counter()
            decode = dataclasses.replace(profile.decode, beam_size=width, plan_widen_to=widen)
            preds = generate_sentences(model, data.store, data.vocab, object_queries(data.test), decode,
                                       torch.device("cpu"))
            m = scorer.score(preds, {k: refs[k] for k in preds})
            sc = output_scores(preds, data.test, scorer)
            hits = identification_hits(preds, data.test)
            row = {"metrics": {k: m[k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")},
                   **{k: v for k, v in sc.items() if k.startswith(("unique_id", "spatial", "description"))},
                   "hits": hits, "cider": m.per_sample["CIDEr-D"], "decode_seconds": round(time.perf_counter() - t, 1)}
            out["rows"][f"{run.name}@{width}" + (f"+widen{widen}" if widen else "")] = row
            print(run.name, width, widen, {k: round(v, 1) for k, v in row["metrics"].items()},
                  "uid", round(row["unique_id_share"], 1), "spatial", round(row["spatial_share_lookalike"], 1),
                  round(row["spatial_share_other"], 1), "true", row["spatial_true_share"], flush=True)
out["seconds"] = round(time.perf_counter() - t0, 1)
(HERE / f"beam_width_{args.name}.json").write_text(json.dumps(out, indent=1, default=float) + "\n")

# Frozen record: kept to show how the results beside it were made (last changed at commit e565069). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: a run's test outputs, beam and sampled, through the disambiguation diagnostics.

For RUN (a folder with best.pt, or RUN/scst with its best.pt): beam search as the run's profile decodes (every
metric, unique identification, the disambiguation diagnostics of crt_core.evaluation.disambiguation), then ten
samples per test object at temperature 1 (top_p 1): their spatial shares (all samples pooled) and the share of
look-alike targets for which at least one of the ten identifies the target. Prints and writes
<name>.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/score_run.py RUN [name]
"""
import json
import sys
import time
from pathlib import Path

import torch

from crt_core.decoding.search import sample_decode
from crt_core.evaluation.disambiguation import disambiguation_scores, is_spatial
from crt_core.evaluation.identification import identifies_target
from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.experiments.grid import output_scores
from crt_core.training import evaluate_run
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.validation import object_queries

HERE = Path(__file__).parent
run = Path(sys.argv[1])
name = sys.argv[2] if len(sys.argv) > 2 else run.name
model, profile, _ = load_run_model(run / "best.pt")
data = prepare_run_data(profile, progress=False)
t0 = time.perf_counter()
with Scorer(spice="off") as scorer:
    ev = evaluate_run(run, "test", data=data, score_fn=scorer.score, write=False, device="cpu")
    out = {"run": str(run), "metrics": {k: ev["metrics"][k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")}}
    scores = output_scores(ev["predictions"], data.test, scorer)
out["beam"] = {k: v for k, v in scores.items() if k.startswith(("unique_id", "spatial", "description", "lookalike",
                                                                 "other_targets", "dest_acc", "target_"))}
queries = object_queries(data.test)
gen = torch.Generator().manual_seed(0)
by_name = {s.image_file: s for s in data.test}
samples: dict[str, list[str]] = {}
for start in range(0, len(queries), 64):
    chunk = queries[start:start + 64]
    toks = sample_decode(model, data.store.batch(chunk), profile.decode.max_len, top_p=1.0, num=10, generator=gen)
    for q, rows in zip(chunk, toks.tolist()):
        samples[q.ref_key] = [data.vocab.decode(r) for r in rows]
look_any, look_spatial, other_spatial = [], [], []
for q in queries:
    scene = by_name[q.image_file]
    metas = [synthetic_meta(o.extra) for o in scene.objects]
    flags = [is_spatial(s, metas) for s in samples[q.ref_key]]
    if metas[q.object_index].get("ambiguous"):
        look_any.append(any(identifies_target(s, scene, q.object_index) for s in samples[q.ref_key]))
        look_spatial += flags
    else:
        other_spatial += flags
out["samples"] = {"per_object": 10, "lookalike_any_of_10_identifies": 100.0 * sum(look_any) / len(look_any),
                  "spatial_share_lookalike": 100.0 * sum(look_spatial) / len(look_spatial),
                  "spatial_share_other": 100.0 * sum(other_spatial) / len(other_spatial),
                  "first_sample": {k: v for k, v in disambiguation_scores(
                      {k: v[0] for k, v in samples.items()}, data.test).items() if k.startswith(("spatial", "desc"))}}
out["seconds"] = round(time.perf_counter() - t0, 1)
print(json.dumps(out, indent=1))
(HERE / f"{name}.json").write_text(json.dumps(out, indent=1) + "\n")

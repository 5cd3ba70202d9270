# Frozen record: kept to show how the results beside it were made (last changed at commit 1d66977). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: a variant against the faithful CRT (g) on the same test objects, with paired image
bootstrap intervals (2,000 resamples, seed 0) of the difference in unique identification of look-alike targets
(hits 0/100 per target) and in per-object CIDEr-D, with the per-target values kept for pooling seeds
(seeds.py). Each run decodes with its own best.pt (a spatial-plan run with
the threshold it chose on valid). Writes versus_faithful_<name>.json beside this script. From the repository root:
    .venv/bin/python results/experiments/lookalikes/versus_faithful.py VARIANT_RUN FAITHFUL_RUN [name]
        [--widen-to N]
``--widen-to N`` decodes the variant with decode.plan_widen_to = N (the samples whose beams all disobey the plan
searched again with N beams; training.validation.plan_consistent_beam_search).
"""
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

from crt_core.data.records import ref_key
from crt_core.evaluation.bootstrap import paired_image_bootstrap
from crt_core.evaluation.identification import identification_hits
from crt_core.evaluation.metrics import Scorer
from crt_core.experiments.grid import output_scores
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.validation import generate_sentences, object_queries

HERE = Path(__file__).parent
argv = sys.argv[1:]
widen_to = None
if "--widen-to" in argv:
    k = argv.index("--widen-to")
    widen_to = int(argv[k + 1])
    del argv[k:k + 2]
variant_run, faithful_run = Path(argv[0]), Path(argv[1])
name = argv[2] if len(argv) > 2 else variant_run.name
t0 = time.perf_counter()
out = {"variant_run": variant_run.name, "faithful_run": faithful_run.name, "plan_widen_to": widen_to}
per = {}
with Scorer(spice="off") as scorer:
    for side, run in (("variant", variant_run), ("faithful", faithful_run)):
        model, profile, _ = load_run_model(run / "best.pt")
        data = prepare_run_data(profile, progress=False)
        decode = (dataclasses.replace(profile.decode, plan_widen_to=widen_to) if side == "variant"
                  else profile.decode)
        preds = generate_sentences(model, data.store, data.vocab, object_queries(data.test), decode,
                                   torch.device("cpu"))
        refs = {ref_key(s.image_file, i): o.instructions for s in data.test for i, o in enumerate(s.objects)}
        m = scorer.score(preds, {k: refs[k] for k in preds})
        sc = output_scores(preds, data.test, scorer)
        per[side] = {"hits": identification_hits(preds, data.test), "cider": m.per_sample["CIDEr-D"]}
        out[side] = {"metrics": {k: m[k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")},
                     "plan_threshold": getattr(getattr(model, "plan", None), "threshold", None),
                     **{k: v for k, v in sc.items() if k.startswith(("unique_id", "spatial", "description"))}}
        print(side, out[side]["metrics"], out[side]["unique_id_share"], flush=True)
out["unique_id_diff"] = paired_image_bootstrap(per["variant"]["hits"], per["faithful"]["hits"])
out["cider_diff"] = paired_image_bootstrap(per["variant"]["cider"], per["faithful"]["cider"])
out["per_target"] = {side: {"hits": per[side]["hits"], "cider": per[side]["cider"]} for side in per}   # for pooling seeds
out["seconds"] = round(time.perf_counter() - t0, 1)
print(json.dumps({k: out[k] for k in ("unique_id_diff", "cider_diff")}, indent=1))
(HERE / f"versus_faithful_{name}.json").write_text(json.dumps(out, indent=1, default=float) + "\n")

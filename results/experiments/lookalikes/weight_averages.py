# Frozen record: kept to show how the results beside it were made (last changed at commit 63d0389). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment, after weight_averages_train.py: for each seed's run folder, best.pt (the loop's pick:
the best point or the best/final average), ema.pt and swa.pt, the plan threshold re-chosen on valid for ema.pt and
swa.pt as a run calibrates its best.pt (``--best-only``: best.pt alone, for runs trained with train.weight_ema); valid and test decoded as a run decodes (plan-consistent beam search);
then, per kind of checkpoint, the 3-seed paired image bootstrap (2,000 draws) against the faithful CRT (g)'s
committed test outputs: BLEU-4, CIDEr-D, unique identification of look-alikes. From the repository root:
    .venv/bin/python results/experiments/lookalikes/weight_averages.py \
        results/experiments/lookalikes/weight_averages.json my_runs/averages/avg_s{0,1,2}
"""
import json, sys, time
from pathlib import Path
import numpy as np, torch
from crt_core.config import get_profile
from crt_core.evaluation.bootstrap import paired_seeds_bootstrap
from crt_core.evaluation.identification import identifies_target, identification_scores
from crt_core.evaluation.object_scores import metric_statistic, object_vectors, run_object_scores
from crt_core.evaluation.predictions import write_predictions
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.training import prepare_run_data
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.evaluate import evaluate_run, load_run_model
from crt_core.training.labelled_batches import plan_threshold_on_valid

if __name__ == "__main__":
    torch.set_num_threads(1)
    t0 = time.time()
    args = [a for a in sys.argv[1:] if a != "--best-only"]
    kinds = ("best.pt",) if "--best-only" in sys.argv else ("best.pt", "ema.pt", "swa.pt")
    out_file = Path(args[0]); runs = [Path(p) for p in args[1:]]
    data = prepare_run_data(get_profile("default"), progress=False)
    result = {"runs": {}}
    dirs = {}
    for run in runs:
        cached = run / "eval_rows.json"
        if cached.is_file():
            result["runs"][run.name] = json.loads(cached.read_text())
            for name in kinds:
                dirs.setdefault(name, []).append(run / ("eval_" + name[:-3]))
            continue
        row = {"best_pt": {k: load_checkpoint(run / "best.pt").get(k) for k in ("step", "value", "averaged_with_final")}}
        for name in kinds:
            if name != "best.pt":
                ck = load_checkpoint(run / name); payload = {k: v for k, v in ck.items() if k != "format"}
                model, _, _ = load_run_model(run / name)
                payload["config"]["model"]["plan_threshold"] = plan_threshold_on_valid(model, data.store, data.valid)["threshold"]
                save_checkpoint(run / name, payload)
            d = run / ("eval_" + name[:-3]); d.mkdir(exist_ok=True)
            r = {}
            for split in ("valid", "test"):
                ev = evaluate_run(run, split, data, checkpoint=name, write=False)
                r[split] = {"CIDEr-D": ev["metrics"]["CIDEr-D"], "BLEU4": ev["metrics"]["BLEU4"]}
                if split == "test":
                    ident = identification_scores(ev["predictions"], data.test)
                    dis = disambiguation_scores(ev["predictions"], data.test)
                    r[split].update(unique_id=ident["unique_id_share"], spatial_look=dis["spatial_share_lookalike"],
                                    spatial_other=dis["spatial_share_other"], spatial_true=dis["spatial_true_share"])
                    write_predictions(d / "predictions.jsonl", ev["predictions"], data.test)
            row[name] = r
            dirs.setdefault(name, []).append(d)
            print(run.name, name, r, flush=True)
        result["runs"][run.name] = row
        cached.write_text(json.dumps(row, default=float))
    faithful = [Path("results/runs") / f"default_crt_g_s{s}" for s in (0, 1, 2)]
    looks = {f"{s.image_file}#{i}": (s, i) for s in data.test for i, o in enumerate(s.objects)
             if (synthetic_meta(o.extra) or {}).get("ambiguous")}
    def hits(d):
        preds = {json.loads(l)["key"]: json.loads(l)["prediction"] for l in (d / "predictions.jsonl").read_text().splitlines() if l.strip()}
        return {k: np.array([100.0 * bool(identifies_target(preds[k], *looks[k])), 1.0]) for k in looks}
    fs = {d: run_object_scores(d, write=False) for d in faithful}
    if len(runs) == 3:
        for name, vd in dirs.items():
            vs = {d: run_object_scores(d, write=False) for d in vd}
            cmp = {m: paired_seeds_bootstrap([object_vectors(vs[d], m) for d in vd], [object_vectors(fs[d], m) for d in faithful],
                                             metric_statistic(m)) for m in ("BLEU4", "CIDEr-D")}
            cmp["unique_id"] = paired_seeds_bootstrap([hits(d) for d in vd], [hits(d) for d in faithful], lambda s: s[..., 0] / s[..., 1])
            result[name + " vs faithful"] = cmp
            print(name, json.dumps(cmp, default=float), flush=True)
    result["seconds"] = round(time.time() - t0, 1)
    out_file.write_text(json.dumps(result, indent=1, default=float) + "\n")

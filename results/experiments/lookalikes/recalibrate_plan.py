# Frozen record: kept to show how the results beside it were made (last changed at commit 64aab5e). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: re-choose a spatial-plan run's threshold τ on the valid split with the current code,
writing a copy of the run whose best.pt carries the new τ (the run itself is left as it is).

Used for variant best trained with a plan head on the look-alike score before its slope was made increasing
(crt_core.models.spatial_plan.SpatialPlan): that head reads nothing but the score, the score reaches the captioner
only through the relations' detached input, and the head's loss reaches no other parameter, so the rest of the
model is what a run with the increasing head trains; only the head's decision changes, and with τ chosen on valid
by the rate rule (crt_core.training.labelled_batches.plan_threshold_on_valid) it is a threshold on the score. From
the repository root:
    .venv/bin/python results/experiments/lookalikes/recalibrate_plan.py RUN OUT_RUN
"""
import json
import shutil
import sys
from pathlib import Path

from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.labelled_batches import plan_threshold_on_valid

run, out = Path(sys.argv[1]), Path(sys.argv[2])
if out.exists():
    raise SystemExit(f"{out} exists; remove it first")
shutil.copytree(run, out, ignore=shutil.ignore_patterns("last.pt"))
model, profile, _ = load_run_model(out / "best.pt")
data = prepare_run_data(profile, progress=False)
chosen = plan_threshold_on_valid(model, data.store, data.valid)
ckpt = load_checkpoint(out / "best.pt")
ckpt["config"]["model"]["plan_threshold"] = chosen["threshold"]
save_checkpoint(out / "best.pt", {k: v for k, v in ckpt.items() if k != "format"})
summary = json.loads((out / "summary.json").read_text())
summary["plan_threshold_valid"] = chosen
summary["recalibrated_from"] = str(run)
(out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
print(json.dumps(chosen, indent=1))

# Frozen record: kept to show how the results beside it were made (last changed at commit cb9da84). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: train variant best (seed argv[1]) exactly as the main job does (its best.pt is the
loop's own: best point or best/final average), with a step hook that also keeps, beside the loop,
(a) an exponential moving average of the weights after every step (decay argv[2], default 0.999; the first
    update starts from the weights after step 1) and
(b) a uniform average of the weights every 50 steps from half the step budget on (stochastic weight averaging),
and writes RUN/ema.pt and RUN/swa.pt (best.pt's payload with those end-of-training weights; their plan threshold
is re-chosen by weight_averages.py). RUN is argv[3] (default my_runs/averages/avg_s<seed>). Then
weight_averages.py and weight_averages_greedy_valid.py. From the repository root:
    .venv/bin/python results/experiments/lookalikes/weight_averages_train.py 0 0.999
"""
import sys
from pathlib import Path
from crt_core.config import get_profile
from crt_core.experiments.variants import variant_profile
from crt_core.training import prepare_run_data
import crt_core.training.loop as L
from crt_core.training.loop import train_run
from crt_core.training.options import TrainOptions
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint

if __name__ == "__main__":
    seed = int(sys.argv[1]); decay = float(sys.argv[2]) if len(sys.argv) > 2 else 0.999
    run = Path(sys.argv[3]) if len(sys.argv) > 3 else Path(f"my_runs/averages/avg_s{seed}")
    profile = variant_profile(get_profile("default"), "best")
    data = prepare_run_data(profile, progress=False)
    ema, swa, n_swa = {}, {}, [0]
    eval_every = 50                      # SWA snapshot interval in steps
    total = {"steps": None}

    def hook(step, model):
        sd = model.state_dict()
        if not ema:
            for k, v in sd.items():
                ema[k] = v.detach().clone().float()
        else:
            for k, v in sd.items():
                ema[k].mul_(decay).add_(v.detach().float(), alpha=1 - decay)
        if total["steps"] and step >= total["steps"] // 2 and step % eval_every == 0:
            n_swa[0] += 1
            for k, v in sd.items():
                if k not in swa:
                    swa[k] = v.detach().clone().float()
                else:
                    swa[k].add_(v.detach().float() - swa[k], alpha=1.0 / n_swa[0])

    orig = L._Run.train
    def train(self, *a, **k):     # the run's step budget, for the second half's SWA snapshots
        total["steps"] = self.epochs * self.batches.steps_per_epoch()
        print("total steps", total["steps"], "eval every", eval_every, flush=True)
        return orig(self, *a, **k)
    L._Run.train = train
    summary = train_run(profile, "crt", None, seed, run, data,
                        options=TrainOptions(step_hook=hook, progress=False))
    best = load_checkpoint(run / "best.pt")
    for name, sd in (("ema.pt", ema), ("swa.pt", swa)):
        payload = {k: v for k, v in best.items() if k != "format"}
        payload["model"] = {k: v.to(best["model"][k].dtype) for k, v in sd.items()}
        save_checkpoint(run / name, payload)
    print("done", seed, "swa points", n_swa[0], summary.get("best_last_average"), flush=True)

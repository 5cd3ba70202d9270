"""train.weight_ema: the moving average of the weights (crt_core.training.weight_average.WeightEMA) against its
product form, its swap in and out of the model, and the training loop that validates, keeps and resumes it."""
from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from crt_core.training import TrainOptions, train_run
from crt_core.training import loop as loop_module
from crt_core.training.checkpoint import load_checkpoint
from crt_core.training.tiny import crash_then_resume, tiny_job, tiny_score
from crt_core.training.weight_average import WeightEMA, averaged_weights


def _product_form(thetas: list[dict[str, torch.Tensor]], decay: float) -> dict[str, torch.Tensor]:
    """θ̄_n = d^n θ_0 + Σ_{k=1..n} (1 − d) d^(n−k) θ_k, in float64."""
    n = len(thetas) - 1
    out = {}
    for name in thetas[0]:
        acc = decay ** n * thetas[0][name].double()
        for k in range(1, n + 1):
            acc = acc + (1 - decay) * decay ** (n - k) * thetas[k][name].double()
        out[name] = acc
    return out


def test_the_update_is_the_papers_product_form_and_skips_integer_buffers():
    torch.manual_seed(0)
    model = nn.BatchNorm1d(3)                        # weights, running stats and an integer counter
    ema = WeightEMA(model, 0.9)
    thetas = [{k: v.clone() for k, v in model.state_dict().items() if torch.is_floating_point(v)}]
    for _ in range(7):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn_like(p))
        model(torch.randn(5, 3))                     # moves the running stats and num_batches_tracked
        ema.update(model)
        thetas.append({k: v.clone() for k, v in model.state_dict().items() if torch.is_floating_point(v)})
    want = _product_form(thetas, 0.9)
    assert "num_batches_tracked" not in ema.shadow and set(ema.shadow) == set(want)
    for name, value in ema.shadow.items():
        assert torch.allclose(value.double(), want[name], atol=1e-6), name


def test_swapped_in_puts_the_average_in_and_the_own_weights_back_even_on_error():
    model = nn.Linear(2, 2)
    ema = WeightEMA(model, 0.5)
    with torch.no_grad():
        model.weight.add_(1.0)
    own = model.weight.detach().clone()
    ema.update(model)
    with averaged_weights(ema, model):
        assert torch.allclose(model.weight, own - 0.5)
    assert torch.equal(model.weight, own)
    with pytest.raises(RuntimeError), averaged_weights(ema, model):
        raise RuntimeError("inside")
    assert torch.equal(model.weight, own)
    with averaged_weights(None, model):              # no average: nothing changes
        assert torch.equal(model.weight, own)


def test_bad_decays_and_saved_averages_are_named():
    model = nn.Linear(2, 2)
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="decay"):
            WeightEMA(model, bad)
    ema = WeightEMA(model, 0.9)
    with pytest.raises(ValueError, match="names"):
        ema.load_state_dict({"weight": torch.zeros(2, 2)})
    with pytest.raises(ValueError, match="shape"):
        ema.load_state_dict({"weight": torch.zeros(3, 2), "bias": torch.zeros(2)})


def test_the_loop_validates_and_keeps_the_average_and_resumes_it(tmp_path, monkeypatch):
    """With train.weight_ema the loop's average equals the product form over the weights after each step,
    best.pt holds the average at its best step, last.pt the raw weights beside the average, and a run that
    crashes mid-way resumes to the same average."""
    torch.set_num_threads(1)
    profile, data = tiny_job(seed=0)
    profile.train = dataclasses.replace(profile.train, weight_ema=0.8, epochs={m: 2 for m in profile.train.epochs})
    starts: list[dict[str, torch.Tensor]] = []

    class Recording(WeightEMA):
        def __init__(self, model, decay):
            super().__init__(model, decay)
            starts.append({k: v.clone() for k, v in self.shadow.items()})

    monkeypatch.setattr(loop_module, "WeightEMA", Recording)
    thetas: dict[int, dict[str, torch.Tensor]] = {}

    def hook(step, model):
        thetas[step] = {k: v.detach().clone() for k, v in model.state_dict().items() if k in starts[0]}

    opts = TrainOptions(checkpoint_every=3, log_every=3, score_fn=tiny_score, progress=False)
    summary = train_run(profile, "crt", None, 0, tmp_path / "ref", data,
                        options=dataclasses.replace(opts, step_hook=hook))
    last, best = load_checkpoint(tmp_path / "ref" / "last.pt"), load_checkpoint(tmp_path / "ref" / "best.pt")
    steps = sorted(thetas)
    assert steps == list(range(1, summary["steps"] + 1))
    want_last = _product_form([starts[0]] + [thetas[s] for s in steps], 0.8)
    assert all(torch.allclose(last["ema"][k].double(), want_last[k], atol=1e-5) for k in want_last)
    assert all(torch.equal(last["model"][k], thetas[steps[-1]][k]) for k in want_last)   # raw weights
    want_best = _product_form([starts[0]] + [thetas[s] for s in steps if s <= best["step"]], 0.8)
    assert all(torch.allclose(best["model"][k].double(), want_best[k], atol=1e-5) for k in want_best)
    assert not all(torch.allclose(best["model"][k], thetas[best["step"]][k]) for k in want_best)

    resumed = crash_then_resume(profile, data, tmp_path / "crashed", opts, crash_step=7)
    assert resumed["resumed_from_step"] == 6
    again = load_checkpoint(tmp_path / "crashed" / "last.pt")
    assert all(torch.equal(again["ema"][k], last["ema"][k]) for k in last["ema"])
    crashed_best = load_checkpoint(tmp_path / "crashed" / "best.pt")["model"]
    assert all(torch.equal(crashed_best[k], v) for k, v in best["model"].items())


def test_a_run_without_the_average_keeps_its_fingerprint():
    """weight_ema None leaves the run config as one saved before the field existed (committed runs still match)."""
    from crt_core.training.run_config import run_fingerprint

    profile, _ = tiny_job(seed=0)
    fp = run_fingerprint({"profile": profile.to_dict()})
    assert "weight_ema" not in fp["profile"]["train"]
    with_ema = dataclasses.replace(profile, train=dataclasses.replace(profile.train, weight_ema=0.99))
    assert run_fingerprint({"profile": with_ema.to_dict()})["profile"]["train"]["weight_ema"] == 0.99

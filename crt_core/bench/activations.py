"""tanh through the sigmoid kernel (:mod:`crt_core.models.activations`) against ``torch.tanh``, side by side in one
run: the kernel on an attention-sized tensor, and the default-size ABEN's greedy decoding and training step with
each (the soft attention is where SAT and ABEN spend their tanh). The ABEN rows swap the function the soft
attention calls, so everything else is the same model, batch and weights; both outputs are compared.
"""
from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from typing import Any

import torch

from crt_core.bench.timing import interleaved_times
from crt_core.bench.training import synthetic_batch
from crt_core.config import get_profile
from crt_core.decoding.search import greedy_decode
from crt_core.models import activations, build_model, lstm_attention
from crt_core.training.objective import caption_loss


@contextlib.contextmanager
def attention_tanh(fn) -> Iterator[None]:
    """Within the block, the soft attention of SAT and ABEN uses ``fn`` as its tanh."""
    previous = lstm_attention.tanh
    lstm_attention.tanh = fn
    try:
        yield
    finally:
        lstm_attention.tanh = previous


def bench_tanh(shape: tuple[int, ...] = (64, 196, 256), repeats: int = 7, aben: bool = True,
               batch_size: int = 32, max_len: int = 24) -> dict[str, Any]:
    """{"kernel": ms of each and the ratio, "aben_greedy" / "aben_step": the same for ABEN} (module docstring)."""
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(0)) * 2
    t = interleaved_times({"torch": lambda: torch.tanh(x), "sigmoid": lambda: activations.tanh(x)}, repeats)
    out: dict[str, Any] = {"shape": list(shape), "threads": torch.get_num_threads(),
                           "kernel": {"torch_ms": 1e3 * t["torch"], "sigmoid_ms": 1e3 * t["sigmoid"],
                                      "speedup": t["torch"] / t["sigmoid"]},
                           "max_abs_diff": float((torch.tanh(x) - activations.tanh(x)).abs().max())}
    if not aben:
        return out
    profile = get_profile("default")
    config = dataclasses.replace(profile.model, method="aben", vocab_size=1000)
    torch.manual_seed(0)
    model = build_model(config).eval()
    feats, tok_in, tok_out = synthetic_batch(batch_size, config.max_regions, config.feat_dim, (14, 14),
                                             torch.device("cpu"))

    def greedy(fn):
        def run():
            with attention_tanh(fn), torch.no_grad():
                return greedy_decode(model, feats, max_len=max_len)
        return run

    def step(fn):
        def run():
            with attention_tanh(fn):
                model.zero_grad(set_to_none=True)
                out_ = model(feats, tok_in)
                (caption_loss(out_.logits, tok_out) + out_.aux_loss).backward()
        return run

    same = torch.equal(greedy(torch.tanh)(), greedy(activations.tanh)())
    g = interleaved_times({"torch": greedy(torch.tanh), "sigmoid": greedy(activations.tanh)}, max(2, repeats // 3))
    model.train()
    s = interleaved_times({"torch": step(torch.tanh), "sigmoid": step(activations.tanh)}, max(2, repeats // 2))
    out["aben_greedy"] = {"batch": batch_size, "max_len": max_len, "torch_s": g["torch"], "sigmoid_s": g["sigmoid"],
                          "speedup": g["torch"] / g["sigmoid"], "same_tokens": same}
    out["aben_step"] = {"batch": batch_size, "torch_ms": 1e3 * s["torch"], "sigmoid_ms": 1e3 * s["sigmoid"],
                        "speedup": s["torch"] / s["sigmoid"]}
    return out


def format_tanh(d: dict[str, Any]) -> list[str]:
    k = d["kernel"]
    lines = [f"[8] tanh as 2σ(2x) − 1 vs torch.tanh, {tuple(d['shape'])}, {d['threads']} thread(s): "
             f"{k['sigmoid_ms']:.2f} ms vs {k['torch_ms']:.2f} ms → {k['speedup']:.2f}× "
             f"(max |difference| {d['max_abs_diff']:.1e})"]
    if "aben_greedy" in d:
        g, s = d["aben_greedy"], d["aben_step"]
        lines.append(f"    ABEN greedy, batch {g['batch']}: {g['sigmoid_s']:.2f} s vs {g['torch_s']:.2f} s → "
                     f"{g['speedup']:.2f}× (same tokens: {g['same_tokens']}); training step, batch {s['batch']}: "
                     f"{s['sigmoid_ms']:.0f} ms vs {s['torch_ms']:.0f} ms → {s['speedup']:.2f}×")
    return lines

"""Training throughput per method, fp32 beside bf16 autocast, at the ``default`` and ``paper`` model sizes.

One optimiser step (forward, eq. (13) loss + the method's auxiliary loss, backward, Adam) on a random batch of
the profile's batch size, with the region count of the profile and a 14x14 grid (SAT/ABEN). The fp32 and bf16
steps of a model are interleaved so that background load hits both alike; the best of ``repeats`` is reported
as training samples per second. bf16 runs ``torch.autocast(device_type, bfloat16)``, the training loop's path;
whether it pays depends on native bf16 (``training.precision.cpu_bf16_support``), reported beside.
Paper size is kept to a few steps so that ``crt bench`` stays short.
"""
from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

import torch

from crt_core.bench.timing import interleaved_times, random_feature_batch
from crt_core.config import METHODS, get_profile
from crt_core.models import build_model
from crt_core.models.base import FeatureBatch
from crt_core.models.dropout import torch_dropout
from crt_core.models.lstm_attention import prefix_inputs, stepwise_prefix
from crt_core.tokens import PAD_ID
from crt_core.training.distributed import autocast_context
from crt_core.training.objective import caption_loss
from crt_core.training.precision import cpu_bf16_support

VOCAB = 1000


def synthetic_batch(batch_size: int, n_regions: int, feat_dim: int, grid: tuple[int, int], device: torch.device,
                    seq_len: int = 16) -> tuple[FeatureBatch, torch.Tensor, torch.Tensor]:
    feats = random_feature_batch(batch_size, n_regions, feat_dim, device=device)
    g = torch.Generator().manual_seed(1)
    feats.grid = torch.randn(batch_size, grid[0], grid[1], feat_dim, generator=g).to(device)
    feats.target_feat, feats.target_box = feats.region_feats[:, 0].clone(), feats.region_boxes[:, 0].clone()
    seq = torch.randint(5, VOCAB, (batch_size, seq_len + 1), generator=g).to(device)
    return feats, seq[:, :-1], seq[:, 1:]


def bench_config(profile, method: str):
    """The profile's model config for ``method`` on the benchmarks' vocabulary (ORT: the context stream only)."""
    return dataclasses.replace(profile.model, method=method, vocab_size=VOCAB,
                               streams=("context",) if method == "ort" else profile.model.streams)


def bench_training_throughput(profiles: tuple[str, ...] = ("default", "paper"),
                              methods: tuple[str, ...] = METHODS, repeats: dict[str, int] | None = None,
                              device: str = "cpu", grid: tuple[int, int] = (14, 14)) -> dict[str, Any]:
    """{profile: {method: {"fp32_samples_per_s", "bf16_samples_per_s", "bf16_speedup", ...}}} measured in one run."""
    dev = torch.device(device)
    repeats = repeats or {"default": 5, "paper": 2}
    native, why = cpu_bf16_support() if dev.type == "cpu" else (torch.cuda.is_bf16_supported(), "cuda")
    out: dict[str, Any] = {"bf16_native": native, "bf16_support": why}
    for name in profiles:
        profile = get_profile(name)
        batch_size = profile.train.batch_size
        rows: dict[str, Any] = {}
        for method in methods:
            config = bench_config(profile, method)
            torch.manual_seed(0)
            model = build_model(config).to(dev).train()
            opt = torch.optim.Adam(model.parameters(), lr=1e-4)
            feats, tok_in, tok_out = synthetic_batch(batch_size, config.max_regions, config.feat_dim, grid, dev)

            def step(bf16: bool) -> None:
                with autocast_context(dev, bf16):
                    out_ = model(feats, tok_in)
                loss = caption_loss(out_.logits, tok_out) + out_.aux_loss.float()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()

            times = interleaved_times({"fp32": lambda: step(False), "bf16": lambda: step(True)},
                                       repeats=repeats.get(name, 2), warmup=1)
            rows[method] = {"params": model.num_parameters(), "batch": batch_size,
                            "fp32_ms_per_step": 1e3 * times["fp32"], "bf16_ms_per_step": 1e3 * times["bf16"],
                            "fp32_samples_per_s": batch_size / times["fp32"],
                            "bf16_samples_per_s": batch_size / times["bf16"],
                            "bf16_speedup": times["fp32"] / times["bf16"]}
        out[name] = rows
    return out


def format_training_throughput(d: dict[str, Any]) -> list[str]:
    lines = [f"[6] training throughput, one Adam step, samples/s fp32 | bf16 autocast (native bf16: "
             f"{d['bf16_native']}, {d['bf16_support']}):"]
    for name, rows in d.items():
        if not isinstance(rows, dict):
            continue
        for method, r in rows.items():
            lines.append(f"    {name:7s} {method:4s} {r['params'] / 1e6:5.1f}M batch {r['batch']}: "
                         f"{r['fp32_samples_per_s']:7.1f} | {r['bf16_samples_per_s']:7.1f} samples/s "
                         f"({r['fp32_ms_per_step']:.0f} | {r['bf16_ms_per_step']:.0f} ms/step, bf16 "
                         f"{r['bf16_speedup']:.2f}×)")
    return lines


def bench_lstm_fast_path(methods: tuple[str, ...] = ("sat", "aben"), profile_name: str = "default",
                         repeats: int = 5, device: str = "cpu", grid: tuple[int, int] = (14, 14),
                         seq_len: int = 20) -> dict[str, Any]:
    """SAT/ABEN training step (fwd + bwd + Adam) with ``decode_prefix``'s teacher-forced fast path beside the
    step-by-step reference (``lstm_attention.stepwise_prefix``), interleaved in one run. Sentence lengths vary
    from half to all of ``seq_len`` (trailing PAD), as batches of real instructions do."""
    dev = torch.device(device)
    profile = get_profile(profile_name)
    batch_size = profile.train.batch_size
    rows: dict[str, Any] = {}
    for method in methods:
        config = dataclasses.replace(profile.model, method=method, vocab_size=VOCAB)
        torch.manual_seed(0)
        model = build_model(config).to(dev).train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        feats, tok_in, tok_out = synthetic_batch(batch_size, config.max_regions, config.feat_dim, grid, dev, seq_len)
        lengths = torch.linspace(seq_len // 2, seq_len, batch_size).long()            # (B,)
        pad = torch.arange(seq_len)[None, :] >= lengths[:, None]                        # (B, T)
        tok_in, tok_out = tok_in.masked_fill(pad.to(dev), PAD_ID), tok_out.masked_fill(pad.to(dev), PAD_ID)

        def step(fast: bool) -> None:
            state = model.encode(feats)
            if fast:
                logits = model.decode_prefix(state, tok_in)
            else:
                logits, _ = stepwise_prefix(model.core, tok_in, **prefix_inputs(state))
            loss = caption_loss(logits, tok_out)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        times = interleaved_times({"fast": lambda: step(True), "reference": lambda: step(False)},
                                  repeats=repeats, warmup=1)
        rows[method] = {"batch": batch_size, "fast_ms_per_step": 1e3 * times["fast"],
                        "reference_ms_per_step": 1e3 * times["reference"],
                        "speedup": times["reference"] / times["fast"]}
    return {"profile": profile_name, "seq_len": seq_len, "rows": rows}


def format_lstm_fast_path(d: dict[str, Any]) -> list[str]:
    lines = [f"[7] SAT/ABEN teacher-forced fast path vs step-by-step reference, one Adam step, {d['profile']} "
             f"size, sentences of {d['seq_len'] // 2}-{d['seq_len']} tokens (caption loss only):"]
    for method, r in d["rows"].items():
        lines.append(f"    {method:4s} batch {r['batch']}: fast {r['fast_ms_per_step']:.0f} ms, reference "
                     f"{r['reference_ms_per_step']:.0f} ms → {r['speedup']:.2f}×")
    return lines


STEP_KERNEL_ARMS = ("ours", "torch dropout", "foreach Adam")


def bench_step_kernels(methods: tuple[str, ...] = METHODS, profile_name: str = "default", repeats: int = 8,
                       device: str = "cpu", grid: tuple[int, int] = (14, 14), seq_len: int = 20) -> dict[str, Any]:
    """One training step (fwd + bwd + Adam) as the training loop takes it (the 16-bit dropout mask of
    :mod:`crt_core.models.dropout`, fused Adam) beside the same step with ``F.dropout`` and beside torch's
    per-tensor (foreach) Adam, the three interleaved in one run, each arm on its own copy of the same model."""
    dev = torch.device(device)
    profile = get_profile(profile_name)
    batch_size = profile.train.batch_size
    rows: dict[str, Any] = {}
    for method in methods:
        config = bench_config(profile, method)
        feats, tok_in, tok_out = synthetic_batch(batch_size, config.max_regions, config.feat_dim, grid, dev, seq_len)
        arms = {}
        for arm in STEP_KERNEL_ARMS:
            torch.manual_seed(0)
            model = build_model(config).to(dev).train()
            opt = torch.optim.Adam(model.parameters(), lr=1e-4, fused=arm != "foreach Adam")

            def step(model=model, opt=opt, reference=arm == "torch dropout") -> None:
                with torch_dropout() if reference else contextlib.nullcontext():
                    out_ = model(feats, tok_in)
                    loss = caption_loss(out_.logits, tok_out) + out_.aux_loss.float()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            arms[arm] = step
        times = interleaved_times(arms, repeats=repeats, warmup=2)
        rows[method] = {"batch": batch_size, **{f"{arm} ms": 1e3 * t for arm, t in times.items()},
                        "dropout speedup": times["torch dropout"] / times["ours"],
                        "fused Adam speedup": times["foreach Adam"] / times["ours"]}
    return {"profile": profile_name, "threads": torch.get_num_threads(), "rows": rows}


def format_step_kernels(d: dict[str, Any]) -> list[str]:
    lines = [f"[9] training step, {d['profile']} size, {d['threads']} thread(s): the loop's (16-bit dropout mask, "
             "fused Adam) beside F.dropout and beside foreach Adam:"]
    for method, r in d["rows"].items():
        lines.append(f"    {method:4s} batch {r['batch']}: {r['ours ms']:.0f} ms | F.dropout "
                     f"{r['torch dropout ms']:.0f} ms ({r['dropout speedup']:.2f}×) | foreach Adam "
                     f"{r['foreach Adam ms']:.0f} ms "
                     f"({r['fused Adam speedup']:.2f}×)")
    return lines

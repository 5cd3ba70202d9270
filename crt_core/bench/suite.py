"""Model and decoding benchmarks, each measured side by side in one run and reported as plain numbers and ratios.

1. ``bench_encoder_layer``: one box-attention encoder layer vs ``torch.nn.TransformerEncoderLayer`` of the same
   size (pre-norm, ReLU, dropout 0.1), forward + backward, N = 32 regions, d = 512, 8 heads, batch 15. Target:
   ratio ≤ 1.3. Timed twice: with Emb(Λ) given (as inside the model, where it is computed once and shared by
   all layers) and with Λ and Emb(Λ) recomputed in the timed region.
2. ``bench_beam_cache``: cached batched beam search vs the full-prefix recompute, k = 3, 20 tokens, batch 64, on
   a medium CRT (d 256, 4 heads, 3 + 3 layers, d_ff 1024, vocabulary 1000, 32 regions); the two outputs are
   asserted identical. Target: speedup ≥ 5. The cached path is ``models.kv_cache`` (preallocated time-major
   cache reordered into a spare buffer, encoder keys shared by a sample's beams, the first step run once per
   sample); ``encode_s`` is the encoder alone, the part both paths share. Measured on the shared 2-core CPU,
   1 thread, side by side with the previous cached path: batch 64, 2 repeats 5.1-5.35× end to end (6.8-7.05×
   decoder only; before 4.9-5.0×); batch 16 (``--quick``) 4.1-4.7× (5.1-6.0×; before 3.2-3.9×). Where the
   cached time goes (batch 16): the decoder's Linear layers about 55 %, the shared encode 20-25 %, attention
   bmm about 9 %, the cache reorder about 7 %.
3. ``bench_greedy_throughput``: greedy sentences per second for the ``default`` and ``paper`` profile model
   sizes, untrained weights with EOS suppressed so every sentence runs the full max_len + 1 steps (worst case).
4. :func:`crt_core.bench.feature_cache.bench_feature_cache`.
5. ``crt_core.bench.training.bench_training_throughput``: training samples/s per method (CRT, ORT, SAT, ABEN) at
   the default and paper model sizes, fp32 beside bf16 autocast (paper size: a few steps).
6. :func:`crt_core.bench.bf16_choice.bf16_choice`: the CPU's capability (model, AVX2 / AVX512 / AMX flags) and
   the default-size bf16/fp32 step ratio of 5., which ``train.bf16=auto`` follows on this CPU model once recorded.
7. :func:`crt_core.bench.runs_at_once.bench_runs_at_once` (CPU only): a default-profile CRT training step alone and
   in as many processes at once as the main job trains runs (``train.parallel_runs``, here 2 when there are two
   logical CPUs), and the throughput that gains.
8. :func:`crt_core.bench.activations.bench_tanh`: tanh as 2σ(2x) − 1 (:mod:`crt_core.models.activations`) against
   ``torch.tanh``: the kernel, and the default-size ABEN's greedy decoding and training step with each.

Also ``paper_parameter_count``: the paper-size CRT's trainable parameters for an assumed vocabulary, beside
the paper's 59M.
"""
from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

import torch
from torch import nn

from crt_core.bench.activations import bench_tanh, format_tanh
from crt_core.bench.bf16_choice import bf16_choice, format_bf16_choice
from crt_core.bench.feature_cache import bench_backbone_bf16, bench_feature_cache
from crt_core.bench.runs_at_once import bench_runs_at_once, format_runs_at_once
from crt_core.bench.timing import best_time, interleaved_times, random_feature_batch
from crt_core.bench.training import (bench_lstm_fast_path, bench_step_kernels, bench_training_throughput,
                                     format_lstm_fast_path, format_step_kernels, format_training_throughput)
from crt_core.config import BEAM_SIZE, ModelConfig, get_profile
from crt_core.decoding.search import beam_search, greedy_decode
from crt_core.geometry import displacement, sinusoidal_embedding
from crt_core.models.attention import BoxEncoderLayer
from crt_core.models.crt import CRTModel
from crt_core.tokens import EOS_ID

PAPER_PARAMS = 59e6            # the paper's stated trainable parameter count
ASSUMED_PAPER_VOCAB = 3000     # PFN-PIC en vocabulary: a few thousand words; our assumption, not a paper number


def bench_encoder_layer(batch_size: int = 15, n_regions: int = 32, d_model: int = 512, n_heads: int = 8,
                        d_ff: int = 2048, repeats: int = 10, device: str = "cpu") -> dict[str, Any]:
    """Box-attention encoder layer vs nn.TransformerEncoderLayer, forward + backward, train mode."""
    torch.manual_seed(0)
    box = BoxEncoderLayer(d_model, n_heads, d_ff, geo_dim=64, dropout=0.1).to(device).train()
    ref = nn.TransformerEncoderLayer(d_model, n_heads, d_ff, dropout=0.1, batch_first=True,
                                     norm_first=True).to(device).train()
    x = torch.randn(batch_size, n_regions, d_model, device=device, requires_grad=True)
    boxes = random_feature_batch(batch_size, n_regions, 1, device=device).region_boxes
    mask = torch.ones(batch_size, n_regions, dtype=torch.bool, device=device)
    geo = sinusoidal_embedding(displacement(boxes))

    def run_box() -> None:
        y, _ = box(x, geo, mask)
        y.sum().backward()

    def run_box_geo() -> None:
        y, _ = box(x, sinusoidal_embedding(displacement(boxes)), mask)
        y.sum().backward()

    def run_ref() -> None:
        ref(x).sum().backward()

    t = interleaved_times({"box": run_box, "box_geo": run_box_geo, "ref": run_ref}, repeats)
    return {
        "shape": f"batch {batch_size}, N {n_regions}, d {d_model}, {n_heads} heads, d_ff {d_ff}",
        "box_layer_ms": 1e3 * t["box"],
        "box_layer_with_geometry_ms": 1e3 * t["box_geo"],
        "torch_layer_ms": 1e3 * t["ref"],
        "ratio": t["box"] / t["ref"],
        "ratio_with_geometry": t["box_geo"] / t["ref"],
        "target_ratio_max": 1.3,
        "met": t["box"] / t["ref"] <= 1.3,
    }


def medium_config(vocab_size: int = 1000, feat_dim: int = 1280) -> ModelConfig:
    """The model of the beam benchmark: between the default (d 128, 2+2) and paper (d 512, 6+6) sizes."""
    return ModelConfig(feat_dim=feat_dim, d_model=256, n_heads=4, n_enc_layers=3, n_dec_layers=3, d_ff=1024,
                       dropout=0.1, vocab_size=vocab_size)


def _peaked_untrained(config: ModelConfig, device: str, suppress_eos: bool = False) -> CRTModel:
    torch.manual_seed(0)
    model = CRTModel(config).to(device).eval()
    with torch.no_grad():
        model.generator.weight.mul_(3.0)      # peaked distributions: fewer near-ties between the two paths
        if suppress_eos:
            model.generator.bias[EOS_ID] = -1e4
    return model


def bench_beam_cache(batch_size: int = 64, beam_size: int = BEAM_SIZE, length: int = 20, n_regions: int = 32,
                     repeats: int = 3, device: str = "cpu") -> dict[str, Any]:
    """Cached batched beam search vs full-prefix recompute on the medium CRT; outputs asserted identical."""
    config = medium_config()
    model = _peaked_untrained(config, device)
    batch = random_feature_batch(batch_size, n_regions, config.feat_dim, device=device)
    kw = dict(beam_size=beam_size, max_len=length - 1, min_len=length)        # exactly `length` tokens
    cached = beam_search(model, batch, use_cache=True, **kw)
    full = beam_search(model, batch, use_cache=False, **kw)
    if not torch.equal(cached, full):
        raise AssertionError(f"cached and full-prefix beam search differ in "
                             f"{int((cached != full).any(1).sum())} of {batch_size} sentences")
    def encode() -> None:     # the part both paths share (the reference then repeats the state per beam)
        with torch.no_grad():
            model.encode(batch)

    t = interleaved_times({"cached": lambda: beam_search(model, batch, use_cache=True, **kw),
                            "full": lambda: beam_search(model, batch, use_cache=False, **kw),
                            "encode": encode}, repeats, warmup=0)
    return {
        "model": f"medium CRT: d {config.d_model}, {config.n_heads} heads, {config.n_enc_layers}+"
                 f"{config.n_dec_layers} layers, d_ff {config.d_ff}, vocab {config.vocab_size}, {n_regions} regions",
        "setting": f"k {beam_size}, {length} tokens, batch {batch_size}",
        "identical_outputs": True,
        "cached_s": t["cached"],
        "full_prefix_s": t["full"],
        "encode_s": t["encode"],
        "speedup": t["full"] / t["cached"],
        "decoder_only_speedup": (t["full"] - t["encode"]) / max(t["cached"] - t["encode"], 1e-9),
        "target_speedup_min": 5.0,
        "met": t["full"] / t["cached"] >= 5.0,
    }


def bench_greedy_throughput(profiles: tuple[str, ...] = ("default", "paper"), batch_size: int = 32,
                            vocab_size: int = ASSUMED_PAPER_VOCAB, repeats: int = 2,
                            device: str = "cpu") -> dict[str, Any]:
    """Greedy sentences per second for the profiles' model sizes (untrained, EOS suppressed: full length)."""
    out: dict[str, Any] = {}
    for name in profiles:
        profile = get_profile(name)
        config = dataclasses.replace(profile.model, vocab_size=vocab_size)
        model = _peaked_untrained(config, device, suppress_eos=True)
        batch = random_feature_batch(batch_size, config.max_regions, config.feat_dim, device=device)
        max_len = profile.decode.max_len
        sec = best_time(lambda: greedy_decode(model, batch, max_len), repeats)
        out[name] = {"d_model": config.d_model, "layers": f"{config.n_enc_layers}+{config.n_dec_layers}",
                     "params": model.num_parameters(), "batch": batch_size, "tokens": max_len + 1,
                     "seconds": sec, "sentences_per_s": batch_size / sec}
    return out


def paper_parameter_count(vocab_size: int = ASSUMED_PAPER_VOCAB) -> dict[str, Any]:
    """Trainable parameters of the paper-size CRT (on the meta device: nothing is allocated)."""
    config = dataclasses.replace(get_profile("paper").model, vocab_size=vocab_size)
    with torch.device("meta"):
        model = CRTModel(config)
    n = sum(p.numel() for p in model.parameters() if p.requires_grad)
    per_word = 2 * config.d_model + 1                 # one embedding row + one generator row and bias
    return {
        "vocab_size_assumed": vocab_size,
        "params": n,
        "paper_params": int(PAPER_PARAMS),
        "difference": int(PAPER_PARAMS) - n,
        "params_without_vocab": n - vocab_size * per_word,
        "vocab_that_would_give_59M": round((PAPER_PARAMS - (n - vocab_size * per_word)) / per_word),
        "note": ("The vocabulary-dependent part is 1025 parameters per word (embedding + generator). With a "
                 "PFN-PIC-sized vocabulary of a few thousand words the count stays below 59M; matching it "
                 "would need ~11k words or parts the paper does not describe (e.g. wider CRB projections or "
                 "extra embeddings). The paper does not break its number down."),
    }


def bench_features() -> dict[str, Any]:
    return bench_feature_cache()


def run_benchmarks(quick: bool = False, device: str = "cpu", threads: int | None = None,
                   record_bf16: bool = False) -> dict[str, Any]:
    """All benchmarks in one run. ``quick`` shrinks repeats and sizes for smoke checks (numbers less stable);
    ``threads`` sets torch's intra-op threads for the run (None: leave torch's default) and is restored after;
    ``record_bf16`` saves the CPU's bf16/fp32 measurement for ``train.bf16=auto`` (``crt bench`` does; on a CPU
    device only)."""
    t0 = time.perf_counter()
    previous_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _run_all(quick, device, t0, record_bf16)
    finally:
        torch.set_num_threads(previous_threads)


def _run_all(quick: bool, device: str, t0: float, record_bf16: bool = False) -> dict[str, Any]:
    result: dict[str, Any] = {"device": str(device), "torch": torch.__version__,
                              "threads": torch.get_num_threads(), "quick": quick}
    if quick:
        result["encoder_layer"] = bench_encoder_layer(repeats=3, device=device)
        result["beam_cache"] = bench_beam_cache(batch_size=16, repeats=1, device=device)
        result["greedy_throughput"] = bench_greedy_throughput(batch_size=8, repeats=1, device=device)
    else:
        result["encoder_layer"] = bench_encoder_layer(device=device)
        result["beam_cache"] = bench_beam_cache(device=device)
        result["greedy_throughput"] = bench_greedy_throughput(device=device)
    result["paper_parameters"] = paper_parameter_count()
    result["feature_cache"] = bench_features()

    result["backbone_bf16"] = bench_backbone_bf16(n_crops=8 if quick else 16, repeats=1 if quick else 2)

    result["training_throughput"] = bench_training_throughput(
        repeats={"default": 1, "paper": 1} if quick else {"default": 5, "paper": 2}, device=device)
    if torch.device(device).type == "cpu":
        result["bf16_choice"] = bf16_choice(result["training_throughput"], record=record_bf16)

    result["lstm_fast_path"] = bench_lstm_fast_path(repeats=1 if quick else 5, device=device)
    result["step_kernels"] = bench_step_kernels(repeats=1 if quick else 8, device=device)
    if torch.device(device).type == "cpu":
        result["runs_at_once"] = bench_runs_at_once(max_processes=max(1, min(2, os.cpu_count() or 1)),
                                                    repeats=2 if quick else 10)
    result["tanh"] = bench_tanh(repeats=3 if quick else 7, batch_size=8 if quick else 32)
    result["total_s"] = time.perf_counter() - t0
    return result


def format_benchmarks(d: dict[str, Any]) -> str:
    """A short human-readable report of ``run_benchmarks``' dict."""
    lines = [f"benchmarks on {d['device']} (torch {d['torch']}, {d['threads']} threads"
             f"{', quick' if d.get('quick') else ''})"]
    e = d["encoder_layer"]
    lines.append(f"[1] box-attention encoder layer vs nn.TransformerEncoderLayer, fwd+bwd, {e['shape']}:")
    lines.append(f"    box {e['box_layer_ms']:.1f} ms (with Λ/Emb {e['box_layer_with_geometry_ms']:.1f} ms), torch "
                 f"{e['torch_layer_ms']:.1f} ms → ratio {e['ratio']:.2f}× (with Λ/Emb "
                 f"{e['ratio_with_geometry']:.2f}×), target ≤ {e['target_ratio_max']}× "
                 f"{'MET' if e['met'] else 'MISSED'}")
    b = d["beam_cache"]
    lines.append(f"[2] cached vs full-prefix beam search, {b['setting']}, {b['model']}:")
    lines.append(f"    cached {b['cached_s']:.2f} s, full prefix {b['full_prefix_s']:.2f} s → speedup "
                 f"{b['speedup']:.1f}× end to end ({b['decoder_only_speedup']:.1f}× without the shared "
                 f"{b['encode_s']:.2f} s encode), identical outputs, target ≥ {b['target_speedup_min']}× "
                 f"{'MET' if b['met'] else 'MISSED'}")
    lines.append("[3] greedy decoding throughput (untrained, full-length sentences):")
    for name, g in d["greedy_throughput"].items():
        lines.append(f"    {name}: d {g['d_model']}, {g['layers']} layers, {g['params'] / 1e6:.1f}M params, batch "
                     f"{g['batch']}, {g['tokens']} tokens → {g['sentences_per_s']:.1f} sentences/s")
    p = d["paper_parameters"]
    lines.append(f"    paper-size CRT: {p['params'] / 1e6:.1f}M parameters with an assumed vocabulary of "
                 f"{p['vocab_size_assumed']} (paper: 59M; {p['params_without_vocab'] / 1e6:.1f}M without the "
                 f"vocabulary part; 59M would need ~{p['vocab_that_would_give_59M']} words)")
    f = d["feature_cache"]
    if f.get("status") == "not available":
        lines.append(f"[4] feature cache: not available ({f.get('reason', '')})")
    else:
        lines.append("[4] feature cache: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                                      for k, v in f.items()))
    if "backbone_bf16" in d:
        g = d["backbone_bf16"]
        lines.append(f"[5] feature extraction, {g['backbone']}, {g['crops']} crops at {g['size']} px, "
                     f"{g['threads']} threads: fp32 {g['fp32_crops_per_s']:.1f} crops/s, features.bf16 "
                     f"(autocast + channels_last) {g['bf16_crops_per_s']:.1f} crops/s → {g['speedup']:.2f}× "
                     f"(bf16 native: {g['bf16_native']}); features agree to cosine {g['mean_cosine']:.4f}, "
                     f"max relative L2 {g['max_relative_l2']:.3f}")
    if "training_throughput" in d:
        lines.extend(format_training_throughput(d["training_throughput"]))
    if "lstm_fast_path" in d:
        lines.extend(format_lstm_fast_path(d["lstm_fast_path"]))
    if "bf16_choice" in d:
        lines.extend(format_bf16_choice(d["bf16_choice"]))
    if "step_kernels" in d:
        lines.extend(format_step_kernels(d["step_kernels"]))
    if "runs_at_once" in d:
        lines.extend(format_runs_at_once(d["runs_at_once"]))
    if "tanh" in d:
        lines.extend(format_tanh(d["tanh"]))
    lines.append(f"total {d['total_s']:.1f} s")
    return "\n".join(lines)

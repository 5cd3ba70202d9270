"""Does training several runs at once pay on this machine? One CRT training step of a profile, timed alone and
then in ``k`` processes at once, for k = 1 … ``max_processes``.

The main job trains ``train.parallel_runs`` runs at once, one process and one torch thread each
(:mod:`crt_core.experiments.parallel_runs`). That pays as much as the machine lets two processes run at full
speed, which a shared host does not always do. Measured on this repository's 2-vCPU AMD EPYC machine in one
session: early on, a default-profile CRT step took 90 ms alone and 131 ms beside a training run on the other
vCPU, and the main job's training ran about 1.35× slower than its record; two hours later this benchmark gave
79.7 ms alone and 78.4 ms with two processes at once (2.03× the throughput). So it measures the machine as it is
when it runs, before a long job starts, not a fixed property of its CPU model.

Each process builds the same model and random batch (:func:`crt_core.bench.training.bench_config`), waits at a
barrier so that all start together, and reports its best-of-``repeats`` step time after ``warmup`` steps. The
result per k: the slowest process's step time, the step-time ratio to k = 1 and the throughput gain
k × t(1) / t(k) (the samples per second of k runs over one run's).
"""
from __future__ import annotations

import multiprocessing as mp
import queue
import time
from typing import Any

import torch

from crt_core.bench.timing import best_time
from crt_core.bench.training import bench_config, synthetic_batch
from crt_core.config import get_profile
from crt_core.models import build_model
from crt_core.training.objective import caption_loss


def _timed_steps(profile_name: str, method: str, repeats: int, warmup: int, barrier: Any, out: Any) -> None:
    """One process: k of these run at once (spawned, so nothing is shared with the parent)."""
    torch.set_num_threads(1)
    profile = get_profile(profile_name)
    config = bench_config(profile, method)
    torch.manual_seed(0)
    model = build_model(config).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    feats, tok_in, tok_out = synthetic_batch(profile.train.batch_size, config.max_regions, config.feat_dim, (14, 14),
                                    torch.device("cpu"))

    def step() -> None:
        result = model(feats, tok_in)
        loss = caption_loss(result.logits, tok_out) + result.aux_loss.float()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()                               # first-call allocations, before the others are waited for
    barrier.wait()
    out.put(best_time(step, repeats=repeats, warmup=warmup))


def step_time_at_once(k: int, profile_name: str = "default", method: str = "crt", repeats: int = 10,
                      warmup: int = 2, timeout_s: float = 600.0) -> float:
    """Seconds per training step of the slowest of ``k`` processes that train at once."""
    if k < 1:
        raise ValueError(f"step_time_at_once: k must be >= 1, got {k}")
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(k), ctx.Queue()
    procs = [ctx.Process(target=_timed_steps, args=(profile_name, method, repeats, warmup, barrier, out))
             for _ in range(k)]
    for p in procs:
        p.start()
    times: list[float] = []
    deadline = time.monotonic() + timeout_s
    try:
        while len(times) < k:           # a process that dies is reported at once, not after the timeout
            try:
                times.append(out.get(timeout=0.5))
            except queue.Empty:
                dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                if dead or time.monotonic() > deadline:
                    why = f"exit codes {dead}" if dead else f"the others not within {timeout_s:.0f} s"
                    raise RuntimeError(f"step_time_at_once: {len(times)} of {k} benchmark processes reported a "
                                       f"time ({why})") from None
    finally:
        for p in procs:
            p.join(timeout=5 if len(times) < k else timeout_s)
            if p.is_alive():
                p.terminate()
    return max(times)


def bench_runs_at_once(max_processes: int = 2, profile_name: str = "default", method: str = "crt",
                       repeats: int = 10) -> dict[str, Any]:
    """{"profile", "method", "logical_cpus", "rows": [{"processes", "step_ms", "slowdown", "throughput_gain"}]}
    for k = 1 … ``max_processes``, measured in this order in one run."""
    if max_processes < 1:
        raise ValueError(f"bench_runs_at_once: max_processes must be >= 1, got {max_processes}")
    rows, alone = [], None
    for k in range(1, max_processes + 1):
        t = step_time_at_once(k, profile_name, method, repeats=repeats)
        alone = t if alone is None else alone
        rows.append({"processes": k, "step_ms": 1e3 * t, "slowdown": t / alone, "throughput_gain": k * alone / t})
    return {"profile": profile_name, "method": method, "logical_cpus": mp.cpu_count(), "rows": rows}


def format_runs_at_once(d: dict[str, Any]) -> list[str]:
    """The report lines of :func:`bench_runs_at_once`."""
    lines = [f"[10] {d['method'].upper()} training steps of the {d['profile']} profile, k processes at once "
             f"({d['logical_cpus']} logical CPUs), one thread each:"]
    for r in d["rows"]:
        lines.append(f"    k={r['processes']}: {r['step_ms']:.1f} ms a step ({r['slowdown']:.2f}× alone) → "
                     f"{r['throughput_gain']:.2f}× one run's throughput")
    return lines

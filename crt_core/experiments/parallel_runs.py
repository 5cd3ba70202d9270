"""Train a grid's runs side by side: ``TrainConfig.parallel_runs`` worker processes, one run each at a time.

Why: the default models are small, so one run cannot keep two CPU cores busy; measured on the 2-core machine
(``crt bench`` kind of step, batch 15), one process with two torch threads trains a default CRT at ~190 samples/s,
two one-thread processes at ~150 samples/s *each*. So ``make paper`` trains two runs at once, each with
``TrainConfig.threads`` = 1.

Results do not depend on ``parallel_runs``: every run seeds itself (crt_core.training.loop) and runs with the same
thread count (``TrainConfig.threads``, which is part of the run's fingerprint, because floating-point reductions
depend on it), whichever worker trains it and whatever runs beside it. ``tests/test_parallel_runs.py`` pins
that: a two-worker grid writes the same metrics as the sequential one.

Each worker loads the run data itself (the feature cache is a file, so this is a cache hit) and starts its own
METEOR process. The longest runs start first (:func:`expected_cost`), so the last run to finish is a short one.
A failing run stops the grid after the runs in flight have finished (no finished work is lost; the next call
resumes), and its error is raised in the caller.

No orphans (:mod:`crt_core.evaluation.lifetime`): an interrupt of the caller (Ctrl-C, a notebook's interrupt, or
SIGTERM where the caller is a main thread with SIGTERM's default action: it then ends the caller as SIGTERM does,
after one line, :func:`~crt_core.evaluation.lifetime.sigterm_raises`) terminates the workers at once. A worker
ends its Java on SIGTERM, ignores SIGINT (its parent decides), and ends itself and its Java when its parent is
gone, SIGKILL included (from its initializer on: a worker still importing ends when it gets there). The workers'
shared METEOR server ends with the caller (``$CRT_JOB_PID``), the resource tracker when the last of them is gone.
"""
from __future__ import annotations

import atexit
import multiprocessing
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable

import torch

from crt_core.config import Profile
from crt_core.evaluation.lifetime import exit_now, job_owner, sigterm_raises, watch_parent
from crt_core.evaluation.metrics import Scorer
from crt_core.experiments.progress import LoopProgress
from crt_core.experiments.variants import variant_profile
from crt_core.stage_timing import WAITING_FOR_WORKERS, stage
from crt_core.training import prepare_run_data

# Relative cost of one epoch per method, measured with `crt bench` (fp32, default size, batch 15, ms per step:
# CRT 80, ORT 62, SAT 171, ABEN 295); used only to order the queue.
METHOD_STEP_COST = {"crt": 1.0, "ort": 0.8, "sat": 2.1, "aben": 3.7}

_WORKER: dict[str, Any] = {}


def expected_cost(profile: Profile, spec: Any) -> float:
    """Epoch cap (a variant's own, :func:`~crt_core.experiments.variants.variant_profile`) × relative step cost: a
    coarse upper bound of a run's length, to order the queue."""
    epochs = variant_profile(profile, getattr(spec, "variant", "") or "").train.epochs
    return epochs.get(spec.method, 1) * METHOD_STEP_COST.get(spec.method, 1.0)


def _init_worker(profile: Profile, data_dir: str | None, threads: int | None, parent: int) -> None:
    """Per worker process: thread count, the run data (cache hit) and one METEOR scorer for all its runs; SIGINT
    ignored, SIGTERM and its parent's end end it and its Java (module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: exit_now(128 + signal.SIGTERM))
    watch_parent(lambda: exit_now(1), parent)       # the pid that spawned it: it may be gone already
    if threads:
        torch.set_num_threads(threads)
    _WORKER["data"] = prepare_run_data(profile, data_dir=data_dir, progress=False)
    scorer = Scorer()
    atexit.register(scorer.close)
    _WORKER["scorer"] = scorer


def _train_in_worker(run_one: Callable[..., Any], profile: Profile, spec: Any, results_dir: str
                     ) -> tuple[str, float]:
    t0 = time.perf_counter()
    run_one(profile, spec, results_dir, _WORKER["data"], _WORKER["scorer"], progress=False)
    return spec.run_id(profile.name), time.perf_counter() - t0


def stop_workers(before: set, grace: float = 5.0) -> None:
    """Terminate the multiprocessing children started since ``before`` (``active_children()`` then), then kill
    those still alive after ``grace`` seconds."""
    workers = [p for p in multiprocessing.active_children() if p not in before]
    for p in workers:
        p.terminate()
    deadline = time.monotonic() + grace
    for p in workers:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in workers:
        if p.is_alive():
            p.kill()
            p.join(1.0)


def run_parallel(run_one: Callable[..., Any], profile: Profile, specs: list[Any], results_dir: Path,
                 data_dir: str | None, workers: int, threads: int | None, progress: bool = True) -> None:
    """``run_one(profile, spec, results_dir, data, scorer, progress=False)``
    (:func:`crt_core.experiments.grid.run_one`, passed in by reference) for each of ``specs`` (none finished) in
    ``workers`` spawned processes, longest first. With ``progress``, a line on stderr after each run says how many
    are done, which are in flight and about how long is left (weighted by :func:`expected_cost`)."""
    queue = sorted(specs, key=lambda s: -expected_cost(profile, s))
    eta = LoopProgress("crt grid", [s.run_id(profile.name) for s in queue],
                       {s.run_id(profile.name): expected_cost(profile, s) for s in queue}, enabled=progress)
    context = multiprocessing.get_context("spawn")      # no forked torch/Java state; works in a Jupyter kernel
    t_all = time.perf_counter()
    before = set(multiprocessing.active_children())
    with sigterm_raises("crt grid: terminated (SIGTERM); its workers and their Java were stopped"), job_owner(), \
            ProcessPoolExecutor(max_workers=min(workers, len(queue)), mp_context=context, initializer=_init_worker,
                                initargs=(profile, data_dir, threads, os.getpid())) as pool:
        try:
            _drive(pool, queue, specs, profile, run_one, results_dir, workers, eta, progress, t_all)
        except BaseException:                       # an interrupt (or SIGTERM) or a failed run: no worker outlives it
            pool.shutdown(wait=False, cancel_futures=True)
            stop_workers(before)
            raise


def _drive(pool: ProcessPoolExecutor, queue: list, specs: list, profile: Profile, run_one: Callable[..., Any],
           results_dir: Path, workers: int, eta: LoopProgress, progress: bool, t_all: float) -> None:
    """Keep ``workers`` runs in flight until the queue is empty; after a failed run, finish those in flight and
    raise its error."""
    done = 0
    failure: BaseException | None = None
    pending: dict[Future, Any] = {}
    while queue or pending:
        while queue and failure is None and len(pending) < workers:
            spec = queue.pop(0)
            pending[pool.submit(_train_in_worker, run_one, profile, spec, str(results_dir))] = spec
        if not pending:
            break
        with stage(WAITING_FOR_WORKERS):       # the workers time their own stages (stage_timing.json)
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        for future in finished:
            spec = pending.pop(future)
            try:
                run_id, seconds = future.result()
            except BaseException as err:        # keep the runs in flight; stop starting new ones
                failure = failure or err
                print(f"{spec.run_id(profile.name)} FAILED: {type(err).__name__}: {err}", flush=True)
                continue
            done += 1
            if progress:
                print(f"[{done}/{len(specs)}] {run_id} done in {seconds:.0f} s "
                      f"({time.perf_counter() - t_all:.0f} s since the grid started, {workers} at once)",
                      flush=True)
            eta.finished(run_id, running=[s.run_id(profile.name) for s in pending.values()])
    if failure is not None:
        raise failure

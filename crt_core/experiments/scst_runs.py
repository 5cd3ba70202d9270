"""A finished cross-entropy run fine-tuned by self-critical training, scored like a run (ours, not the paper's).

``crt scst RUN`` (:func:`scst_run`) reads ``RUN/best.pt``, trains with :func:`crt_core.training.scst.scst_train`
and writes ``RUN/scst/``: ``best.pt`` (the best epoch by valid reward, with the run's config and the
:class:`~crt_core.training.scst.ScstConfig`), ``last.pt`` (resume), ``curve.json``, ``predictions.jsonl`` and
``metrics.json`` (every metric of a run, the target checks, unique identification and the disambiguation
diagnostics, from :func:`crt_core.experiments.grid.output_scores`). The run's own files are not touched.

With ``listener_weight`` > 0 the reward adds the reranking listener's probability of the true target
(:func:`crt_core.training.listener.train_rerank_listener`: train split only, its own seed; never the evaluation
listener). ``RUN/scst/metrics.json`` is written last: its presence marks the fine-tuning finished.
"""
from __future__ import annotations

import dataclasses
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch

from crt_core.data.splits import references_of
from crt_core.data.vocab import tokenize
from crt_core.evaluation.cider_reward import CiderReward
from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.predictions import write_predictions
from crt_core.experiments.grid import RunSpec, output_scores, run_grid
from crt_core.experiments.run_diagnostics import run_diagnostics
from crt_core.experiments.variants import SCST_DIR
from crt_core.models.listener import ListenerConfig
from crt_core.paths import atomic_write_text, display_path, resolve, sha256_file
from crt_core.training.checkpoint import CheckpointError, save_checkpoint
from crt_core.training.distributed import resolve_device
from crt_core.training.evaluate import evaluate_run, load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.listener import load_rerank_listener, train_rerank_listener
from crt_core.training.scst import ScstConfig, ScstReward, scst_train



def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True, default=str))


def reward_listener(cfg: ScstConfig, data: Any, out_dir: Path, progress: bool) -> tuple[Any, dict[str, Any] | None]:
    """The reward listener of ``cfg`` (loaded from ``cfg.listener``, trained there on the train split when the
    file is missing), or (None, None) without a listener term."""
    if cfg.listener_weight <= 0:
        return None, None
    path = Path(cfg.listener)
    listener, meta = (load_rerank_listener(path, data.vocab) if path.is_file()
                      else train_rerank_listener(data, out_path=path, progress=progress))
    check_reward_listener(meta, path)
    return listener, meta


def check_reward_listener(meta: dict[str, Any], path: Path) -> None:
    """The reward listener must have seen the train split only and must not be the evaluation listener (its
    seed differs from :class:`~crt_core.models.listener.ListenerConfig`'s default, the evaluation listener's)."""
    if meta.get("splits_seen") != ["train"]:
        raise ValueError(f"{path}: field 'meta.splits_seen': the reward listener saw {meta.get('splits_seen')}, "
                         "not only the train split")
    if meta.get("seed") is None or meta.get("seed") == ListenerConfig().seed:
        raise ValueError(f"{path}: field 'meta.seed': {meta.get('seed')} is the evaluation listener's seed; a "
                         "reward listener needs its own")


def scst_run(run_dir: str | Path, cfg: ScstConfig | None = None, data: Any = None, device: str | None = None,
             scorer: Scorer | None = None, progress: bool = True) -> dict[str, Any]:
    """Fine-tune ``run_dir``'s best checkpoint with SCST and score the result on the test split (module
    docstring); a finished fine-tuning of the same config is read back."""
    run_dir = Path(run_dir)
    cfg = cfg or ScstConfig()
    out = run_dir / SCST_DIR
    source = run_dir / "best.pt"
    if not source.is_file():
        raise CheckpointError(f"{display_path(source)}: no checkpoint to fine-tune (train the run first)")
    identity = {"scst": dataclasses.asdict(cfg), "source_sha256": sha256_file(source),
                "listener_sha256": sha256_file(cfg.listener) if cfg.listener and Path(cfg.listener).is_file()
                else None}
    done = out / "metrics.json"
    if done.is_file():
        previous = json.loads(done.read_text(encoding="utf-8"))
        if previous.get("scst_identity") == json.loads(json.dumps(identity)):
            return previous
    out.mkdir(parents=True, exist_ok=True)
    dev = resolve_device(device or "auto")
    model, profile, _ = load_run_model(source, device=dev)
    data = data if data is not None else prepare_run_data(profile, device=str(dev), progress=progress)
    train_refs = references_of(data.train)
    listener, listener_meta = reward_listener(cfg, data, out, progress)
    if cfg.listener:                     # trained just now when it was missing: record the file it wrote
        identity["listener_sha256"] = sha256_file(cfg.listener)
    reward = ScstReward(CiderReward({k: [tokenize(r) for r in v] for k, v in train_refs.items()}),
                        {**train_refs, **references_of(data.valid)}, listener, data.store, data.vocab,
                        cfg.listener_weight)
    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    result = scst_train(model, data, cfg, reward, dev, last_path=out / "last.pt", run_config=profile.to_dict(),
                        progress=progress)
    train_s = time.perf_counter() - t0
    model.load_state_dict(result["best_state"])
    save_checkpoint(out / "best.pt", {"config": profile.to_dict(), "model": model.state_dict(),
                                      "scst": dataclasses.asdict(cfg), "step": result["curve"][-1]["steps"],
                                      "selection_metric": "valid_reward", "best_epoch": result["best_epoch"]})
    _write_json(out / "curve.json", {"curve": result["curve"], "best_epoch": result["best_epoch"]})
    own_scorer = scorer is None
    scorer = scorer or Scorer()
    try:
        t1 = time.perf_counter()
        ev = evaluate_run(out, "test", data=data, score_fn=scorer.score, write=False, device=str(dev))
        write_predictions(out / "predictions.jsonl", ev["predictions"], data.test)
        metrics = dict(ev["metrics"], unit="object", samples=ev["samples"])
        metrics.update(output_scores(ev["predictions"], data.test, scorer))
        metrics.update(run_diagnostics(model, data, seed=cfg.seed, max_len=profile.decode.max_len))
    finally:
        if own_scorer:
            scorer.close()
    metrics.update({"spice_status": ev["spice_status"], "selection_metric": "valid_reward",
                    "best_epoch": result["best_epoch"], "train_seconds": round(train_s, 2),
                    "eval_seconds": round(time.perf_counter() - t1, 2), "decode": ev["decode"],
                    "source_run": display_path(run_dir), "reward_listener": listener_meta,
                    "scst_identity": identity})
    _write_json(done, metrics)          # written last: its presence marks the fine-tuning finished
    return metrics


# The main job's SCST rows: the faithful CRT (g) of every seed, fine-tuned with CIDEr-D as the only reward.
# - The mean of the other samples as baseline (Luo 2020), not the greedy sentence: with the greedy baseline the
#   default profile's valid reward fell from 0.95 to 0.09 in one epoch (results/experiments/
#   lookalikes/scst_greedy_baseline_curve.json).
# - No listener term: a reward listener must first pick the target of the look-alike references with a spatial
#   expression far more often than a direction-blind one, and the one with object boxes did not (40.0% against
#   40.4% without boxes, listeners_boxes_blind_e10.json there).
MAIN_JOB_SCST = ScstConfig(baseline="mean")


_FORKED: dict[str, Any] = {}


def _scst_worker(job: tuple[str, ScstConfig]) -> dict[str, Any]:
    """One fine-tuning in a forked worker (:func:`ensure_scst_runs`): its own METEOR client, the parent's data."""
    torch.set_num_threads(_FORKED["threads"])
    return scst_run(job[0], job[1], data=_FORKED["data"], progress=False)


def ensure_scst_runs(profile: Any, results_dir: str | Path = "results/runs", seeds: tuple[int, ...] | None = None,
                     cfg: ScstConfig = MAIN_JOB_SCST, data: Any = None, progress: bool = False) -> list[dict[str, Any]]:
    """The SCST row's fine-tunings (:data:`MAIN_JOB_SCST`, its seed the run's): each seed's faithful CRT (g)
    trained first where it is missing (:func:`~crt_core.experiments.grid.run_grid`), then fine-tuned where
    ``RUN/scst/`` is missing or was made otherwise (:func:`scst_run`), ``profile.train.parallel_runs`` at once
    in forked processes. Each runs with ``profile.train.threads`` torch threads (where set), as the runs train,
    so its numbers do not depend on how many run beside it. Returns their metrics, in seed order."""
    seeds = tuple(profile.seeds if seeds is None else seeds)
    specs = [RunSpec("crt", "g", seed) for seed in seeds]
    results_dir = resolve(results_dir)
    run_grid(profile, specs, results_dir=results_dir, data=data, progress=progress)
    data = data if data is not None else prepare_run_data(profile, progress=progress)
    jobs = [(str(results_dir / spec.run_id(profile.name)), dataclasses.replace(cfg, seed=spec.seed)) for spec in specs]
    threads, previous = profile.train.threads or torch.get_num_threads(), torch.get_num_threads()
    workers = min(int(profile.train.parallel_runs or 1), len(jobs))
    try:
        if workers > 1:
            _FORKED.update(data=data, threads=threads)
            with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork")) as pool:
                return list(pool.map(_scst_worker, jobs))
        torch.set_num_threads(threads)
        with Scorer() as scorer:
            return [scst_run(run_dir, job_cfg, data=data, scorer=scorer, progress=progress) for run_dir, job_cfg in jobs]
    finally:
        _FORKED.clear()
        torch.set_num_threads(previous)

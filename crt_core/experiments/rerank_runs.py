"""Listener-reranked decoding as its own row of the tables: "CRT + listener reranking" (and ABEN's).

For each finished run it is asked for (notebook 07: CRT (g) and ABEN, every seed), :func:`rerank_run`

1. draws the candidates from the K final beams and :data:`RERANK_SAMPLES` nucleus samples per query, and
   chooses K and λ on the **valid** split with the *reranking* listener (:func:`.rerank_study.tune_rerank`;
   the grid and the chosen pair are recorded);
2. decodes the **test** split twice in one process, plain beam search (the run's own beam size) and reranked,
   timing both (sentences/s side by side);
3. scores the reranked sentences like a run (:func:`.experiments.run_one`): every metric in the object and the
   instruction unit, the target checks, unique identification of look-alike targets (with the reranked − plain
   difference and its 95% paired image bootstrap), the destination parser, the output diagnostics, and the
   *evaluation* listener's accuracies (``listener_*``, the tables' listener columns);
4. writes ``RUN/rerank/metrics.json`` and ``RUN/rerank/predictions.jsonl`` (the run's own files stay as they are).

The two listeners: the reranking one (``results/listener/<profile>/rerank.pt``, seed
:data:`crt_core.training.listener.RERANK_LISTENER_SEED`) and the evaluation one
(:func:`crt_core.experiments.listener_runs.load_or_train_listener`, seed 0) are both trained on the train split
only; :func:`crt_core.training.listener.check_listeners_independent` is enforced before anything is
decoded, and both are named in the provenance of every result.
"""
from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from crt_core.decoding.rerank import RerankConfig
from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.predictions import write_predictions
from crt_core.experiments.grid import output_scores, read_json
from crt_core.experiments.listener_runs import listener_dir
from crt_core.experiments.rerank_study import compare_on_test, tune_rerank
from crt_core.experiments.results import unit_columns
from crt_core.paths import atomic_write_text, display_path, resolve, sha256_file
from crt_core.training import load_run_model
from crt_core.training.checkpoint import CheckpointError
from crt_core.training.listener import (RERANK_LISTENER_SEED, check_listeners_independent, load_rerank_listener,
                                        save_listener, train_rerank_listener)

RERANK_DIR = "rerank"                               # RUN/rerank/{metrics.json, predictions.jsonl}
KS = (3, 5, 8)                                      # the valid-split grid of :func:`rerank_run`
LAMBDAS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
# Nucleus samples added to the K beams. Beam search alone almost never writes a spatial expression (0 of 97
# look-alike test targets for CRT (g)), while among ten samples per target one identifies it for about 18%:
# a reranker can only choose a candidate it is given.
RERANK_SAMPLES = 10


def rerank_listener_path(profile_name: str, root: str | Path = "results/listener") -> Path:
    return listener_dir(profile_name, root) / "rerank.pt"


def load_or_train_rerank_listener(profile: Any, data: Any, cfg: Any) -> tuple[Any, dict[str, Any], Path]:
    """The profile's reranking listener: ``cfg`` (the evaluation listener's settings) with the reranking seed,
    trained on the train split once and kept at :func:`rerank_listener_path`; retrained when the saved one has
    other settings or another vocabulary. Returns (listener, meta, path)."""
    want = dataclasses.replace(cfg, seed=RERANK_LISTENER_SEED)
    path = resolve(rerank_listener_path(profile.name))
    if path.is_file():
        try:
            listener, meta = load_rerank_listener(path, data.vocab)
            if meta.get("config") == dataclasses.asdict(want):
                return listener, meta, path
        except (CheckpointError, ValueError):
            pass                                   # another vocabulary or an unreadable file: train afresh
    t0 = time.perf_counter()
    listener, meta = train_rerank_listener(data, want)
    meta["train_seconds"] = round(time.perf_counter() - t0, 2)

    path.parent.mkdir(parents=True, exist_ok=True)
    save_listener(path, listener, data.vocab, meta)
    return listener, meta, path


def _stale(out_file: Path, identity: dict[str, Any]) -> bool:
    """Whether ``RUN/rerank/metrics.json`` is missing or was made with another checkpoint, reranking listener,
    evaluation listener or valid grid."""
    if not out_file.is_file():
        return True
    old = json.loads(out_file.read_text(encoding="utf-8"))
    return any(old.get(k) != v for k, v in identity.items())


def rerank_run(run_dir: str | Path, data: Any, rerank: tuple[Any, dict[str, Any], Path],
               evaluation: tuple[Any, dict[str, Any]], scorer: Any, ks: Sequence[int] = KS,
               lambdas: Sequence[float] = LAMBDAS, device: str = "cpu") -> dict[str, Any]:
    """Tune on valid, decode and score test (module docstring); read back when done for this checkpoint and
    reranking listener. ``rerank`` = (listener, meta, path); ``evaluation`` = (listener, report)."""

    run_dir = Path(run_dir)
    out_dir = run_dir / RERANK_DIR
    ckpt_path = run_dir / "best.pt"
    if not ckpt_path.is_file():
        raise CheckpointError(f"{display_path(ckpt_path)}: no checkpoint to rerank (train the run first)")
    r_listener, r_meta, r_path = rerank
    e_listener, e_report = evaluation
    check_listeners_independent(r_meta, e_report)
    ckpt_sha, listener_sha = sha256_file(ckpt_path), sha256_file(r_path)
    identity = {"checkpoint_sha256": ckpt_sha, "rerank_listener_sha256": listener_sha,
                "evaluation_listener": {"config": e_report.get("config"), "vocab_sha": e_report.get("vocab_sha"),
                                        "train_examples": e_report.get("train_examples")},
                "grid": {"ks": [int(k) for k in ks], "lambdas": [float(v) for v in lambdas]},
                "rerank_samples": RERANK_SAMPLES}
    if not _stale(out_dir / "metrics.json", json.loads(json.dumps(identity))):
        return json.loads((out_dir / "metrics.json").read_text(encoding="utf-8"))
    model, profile, _ = load_run_model(ckpt_path, device=device)
    base = RerankConfig(length_penalty=profile.decode.length_penalty, max_len=profile.decode.max_len, seed=0,
                        rerank_samples=RERANK_SAMPLES,
                        rerank_listener=display_path(r_path))
    t0 = time.perf_counter()
    chosen, grid = tune_rerank(model, data, r_listener, base, ks=ks, lambdas=lambdas,
                               plain_beam=profile.decode.beam_size, device=device)
    tune_s = time.perf_counter() - t0
    cmp = compare_on_test(model, data, r_listener, e_listener, chosen, plain_beam=profile.decode.beam_size,
                          max_len=profile.decode.max_len, device=device, score_fn=scorer.score,
                          plan_widen_to=profile.decode.plan_widen_to)
    preds = cmp["predictions"]["reranked"]
    plain, reranked = cmp["plain beam"], cmp["reranked"]
    metrics: dict[str, Any] = {k: v for k, v in reranked.items() if k not in ("examples", "seconds")
                               and not k.startswith("eval_listener")}
    metrics.update(unit="object", samples=cmp["n"])
    metrics.update(output_scores(preds, data.test, scorer))
    metrics.update(listener_target_accuracy=reranked["eval_listener_target_accuracy"],
                   listener_dest_accuracy=reranked["eval_listener_dest_accuracy"],
                   listener_both_accuracy=reranked["eval_listener_both_accuracy"])
    gain = cmp["unique_identification"]
    metrics.update({
        "decoding": "listener-reranked beam search", "rerank": chosen.record(), "valid_grid": grid,
        "tune_seconds": round(tune_s, 2),
        "sentences_per_s": reranked["sentences_per_s"], "plain_sentences_per_s": plain["sentences_per_s"],
        "slowdown": round(plain["sentences_per_s"] / reranked["sentences_per_s"], 2),
        "plain": {k: plain[k] for k in ("BLEU4", "CIDEr-D", "eval_listener_target_accuracy",
                                        "eval_listener_dest_accuracy", "sentences_per_s") if k in plain},
        "unique_identification_gain": gain,
        "checkpoint": display_path(ckpt_path), "rerank_listener": display_path(r_path), **identity,
        "listeners": {"reranking": {k: r_meta.get(k) for k in ("role", "seed", "trained_on", "splits_seen")},
                      "evaluation": {"role": "evaluation (scores the outputs, never used to decode)",
                                     "seed": (e_report.get("config") or {}).get("seed"),
                                     "trained_on": e_report.get("trained_on")}},
        })
    metrics = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in metrics.items()
               if v is not None or k == "SPICE"}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_predictions(out_dir / "predictions.jsonl", preds, data.test, extra={"plain": cmp["predictions"]["plain beam"]})
    atomic_write_text(out_dir / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True, default=str))
    return metrics


_FORKED: dict[str, Any] = {}          # what forked workers of :func:`rerank_grid` read (no pickling)


def _rerank_worker(run_dir: str) -> str:
    """One :func:`rerank_run` in a forked worker, with that worker's own METEOR process."""
    if "scorer" not in _FORKED:
        _FORKED["scorer"] = Scorer()
    rerank_run(run_dir, _FORKED["data"], _FORKED["rerank"], _FORKED["evaluation"], _FORKED["scorer"],
               device=_FORKED["device"])
    return run_dir


def rerank_grid(profile: Any, data: Any, run_ids: Sequence[str], results_dir: str | Path,
                rerank: tuple[Any, dict[str, Any], Path], evaluation: tuple[Any, dict[str, Any]],
                device: str = "cpu", workers: int = 1) -> pd.DataFrame:
    """:func:`rerank_run` for each run id, then one summary row per run. ``workers`` > 1 reranks that many runs
    at once in forked processes (each with one METEOR process); every run's numbers are its own, whichever
    worker made them, except the timing columns."""
    results_dir = resolve(results_dir)
    dirs = [str(results_dir / run_id) for run_id in run_ids]
    if workers > 1 and len(dirs) > 1:
        _FORKED.update(data=data, rerank=rerank, evaluation=evaluation, device=device)
        try:
            with ProcessPoolExecutor(max_workers=min(workers, len(dirs)),
                                     mp_context=multiprocessing.get_context("fork")) as pool:
                list(pool.map(_rerank_worker, dirs))
        finally:
            _FORKED.clear()
    else:
        scorer = Scorer()
        try:
            for run_dir in dirs:
                rerank_run(run_dir, data, rerank, evaluation, scorer, device=device)
        finally:
            scorer.close()
    return rerank_summary(load_rerank_results(results_dir, profile.name))


def _run_of(metrics_file: Path) -> dict[str, Any]:
    """The run.json beside a ``RUN/rerank/metrics.json`` (a clear error when it is missing)."""
    run_file = metrics_file.parent.parent / "run.json"
    if not run_file.is_file():
        raise FileNotFoundError(f"{run_file}: missing beside {metrics_file}")
    return read_json(run_file)


def load_rerank_results(results_dir: str | Path, profile: str | None = None) -> pd.DataFrame:
    """One row per reranked run, shaped like :func:`.experiments.load_results` (method, condition, seed and every
    number of ``RUN/rerank/metrics.json``, ``<metric>@instruction`` columns included)."""
    rows = []
    for metrics_file in sorted(Path(results_dir).glob(f"*/{RERANK_DIR}/metrics.json")):
        run = _run_of(metrics_file)
        if profile is not None and run.get("profile") != profile:
            continue
        metrics = read_json(metrics_file)
        for field in ("rerank", "unique_identification_gain"):
            if not isinstance(metrics.get(field), dict):
                raise ValueError(f"{metrics_file}: field {field!r} is missing or not an object (written by "
                                 f"rerank_runs.rerank_run; delete the folder to rerank the run)")
        row = {"run_id": metrics_file.parent.parent.name, "profile": run.get("profile"),
               "method": run.get("method"), "condition": run.get("condition"), "seed": run.get("seed"),
               "K": metrics["rerank"]["rerank_candidates"], "lambda": metrics["rerank"]["rerank_lambda"]}
        row.update({k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
        row["plain_unique_id"] = metrics["unique_identification_gain"].get("plain_share")
        row["unique_id_gain"] = metrics["unique_identification_gain"].get("diff")
        row["gain_ci95"] = metrics["unique_identification_gain"].get("ci95")
        plain = metrics.get("plain") if isinstance(metrics.get("plain"), dict) else {}
        row["plain_BLEU4"] = plain.get("BLEU4")
        plain_metrics = metrics_file.parent.parent / "metrics.json"     # the run's own plain beam search
        row["plain_dest_accuracy"] = (read_json(plain_metrics).get("dest_accuracy") if plain_metrics.is_file()
                                      else None)
        row.update(unit_columns(metrics))
        rows.append(row)
    return pd.DataFrame(rows)


def rerank_summary(df: pd.DataFrame) -> pd.DataFrame:
    """The notebook's view: per reranked run, K, λ, the plain → reranked unique-identification share with the
    gain's 95% interval, the destination accuracy and BLEU-4 of plain beam search (the run's own metrics.json)
    beside the reranked ones, CIDEr-D, the evaluation listener's target accuracy and both decodings' speed."""
    if df.empty:
        return df
    cols = ["run_id", "K", "lambda", "plain_unique_id", "unique_id_share", "unique_id_gain", "gain_ci95",
            "plain_dest_accuracy", "dest_accuracy", "plain_BLEU4", "BLEU4", "CIDEr-D", "listener_target_accuracy",
            "plain_sentences_per_s", "sentences_per_s", "slowdown"]
    return df[[c for c in cols if c in df.columns]].reset_index(drop=True)


def pooled_identification_hits(results_dir: str | Path, profile: str, method: str = "crt"
                               ) -> tuple[dict[str, float], dict[str, float], int]:
    """Per look-alike test key, the mean over the method's reranked seeds of the reranked and the plain hit (0/100),
    for the claims table's paired image bootstrap: (reranked, plain, number of seeds)."""
    rer: dict[str, list[float]] = {}
    pla: dict[str, list[float]] = {}
    seeds = 0
    for metrics_file in sorted(Path(results_dir).glob(f"*/{RERANK_DIR}/metrics.json")):
        run = _run_of(metrics_file)
        if run.get("profile") != profile or run.get("method") != method or run.get("condition") != "g":
            continue
        hits = (read_json(metrics_file).get("unique_identification_gain") or {}).get("hits")
        if not hits:
            continue
        seeds += 1
        for k, v in hits["reranked"].items():
            rer.setdefault(k, []).append(float(v))
        for k, v in hits["plain"].items():
            pla.setdefault(k, []).append(float(v))
    mean = (lambda d: {k: sum(v) / len(v) for k, v in d.items()})
    return mean(rer), mean(pla), seeds

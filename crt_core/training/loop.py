"""The training loop: one function trains every method, because the models share one interface.

    summary = train_run(get_profile("default"), "crt", None, seed=0, run_dir="my_runs/default_crt_g_s0")

(the grid's folder name, ``<profile>_<method>_<condition>_s<seed>``: :meth:`crt_core.experiments.grid.RunSpec.run_id`).

What a run does (the paper's section V-A and Table I unless said otherwise):

- Adam (β = 0.9, 0.999), lr 5e-4, batch 15, ``TrainConfig.epochs[method]`` epochs over the train samples
  (image, object, instruction), reshuffled every epoch by a seeded ``torch.Generator`` (:mod:`.feeder`). ABEN may
  be capped to ``TrainConfig.aben_max_samples`` samples (a seeded subset; the paper used 4,000).
- Loss :func:`.objective.caption_loss` (eq. 13) plus the model's auxiliary loss (SAT's doubly stochastic term,
  ABEN's attention-branch loss; 0 for CRT/ORT). Schedule ``constant`` or ``noam``; optional gradient clipping.
- Every :func:`.plateau.eval_interval` training samples (``evals_per_epoch`` per epoch, or every
  ``eval_every_samples``), and once at the end, the valid split is greedy-decoded (one sentence per (image,
  object)) and scored (:mod:`.validation`); the checkpoint with the best selection metric is kept as ``best.pt``.
  The selection metric is SPICE when it can be computed and CIDEr-D otherwise. With ``train.weight_ema`` the
  weights validated and kept are a moving average of the trajectory (:mod:`.weight_average`; ours, not the
  paper's). The run stops on its plateau rule (``patience`` validations without a new best) or at its epoch cap
  (:mod:`.plateau`); summary.json says which (``stop_reason``) and where the best checkpoint is (``best_step``,
  ``best_epoch``).
- ``last.pt`` is written every ``train.checkpoint_every_steps`` optimiser steps (and every
  ``checkpoint_every_minutes`` when set), and at the end. It holds everything needed to
  continue *bit-identically*: configs, model, optimiser, schedule step, every RNG state (per rank under DDP), the
  data order and the position within it, best-so-far, the curves and the partial loss window.
- Curves go to ``RUN/curves/loss.jsonl`` and ``RUN/curves/valid.jsonl``, rewritten at every checkpoint (so they
  always agree with ``last.pt``); ``RUN/config.json`` says how the run was made, ``RUN/summary.json`` what came out.
  A validation record holds the step, epoch, selection metric and value, the scores, ``distinct`` (distinct
  greedy sentences over the valid objects: 1-3 says the checkpoint ignores its input) and the seconds it took.

Devices: ``TrainConfig.device="auto"`` picks CUDA when available, else the CPU. ``TrainConfig.bf16`` turns on
bf16 autocast (:mod:`.precision`: ``"auto"`` = on CUDA, and on a CPU where ``crt bench`` measured a gain,
:mod:`.bf16_auto`; the run records what was used). On the CPU
``torch.use_deterministic_algorithms`` is on for the run, which bit-identical resume relies on. Under DDP only
rank 0 validates and writes files (:mod:`.distributed`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel as DDP
from tqdm.auto import tqdm

from crt_core.config import Profile, sees_target
from crt_core.data.splits import references_of, samples_of
from crt_core.folders import claim_folder
from crt_core.models import build_model
from crt_core.paths import atomic_write_text, display_path, display_paths, read_json
from crt_core.stage_timing import TRAINING_STEPS, VALIDATION, stage
from crt_core.training.checkpoint import (CheckpointError, capture_rng_states, load_checkpoint, restore_rng_states,
                                          save_checkpoint, seed_everything)
from crt_core.training.distributed import (DistContext, autocast_context, barrier, broadcast_object, gather_objects,
                                           init_distributed, mean_over_ranks, resolve_device)
from crt_core.training.evaluate import remove_stale_outputs
from crt_core.training.feeder import (RunData, TrainingData, epochs_for, max_train_samples,
                                      prepare_run_data, subset_samples)
from crt_core.training.objective import caption_loss, learning_rate, schedule_record
from crt_core.training.options import StepHook, TrainOptions
from crt_core.training.plateau import check_plateau_config, eval_interval, patience_exhausted, run_train_config
from crt_core.training.precision import resolve_bf16
from crt_core.training.run_config import (check_same_run, data_fingerprint, is_older_run_folder, model_inputs,
                                         run_fingerprint, run_model_config)
from crt_core.training.run_state import RunState, write_curves
from crt_core.training.runlock import run_lock
from crt_core.training.labelled_batches import labelled_store, plan_threshold_on_valid
from crt_core.training.weight_average import WeightEMA, average_states, averaged_weights
from crt_core.training.same_kind import same_kind_auc
from crt_core.training.validation import (choose_selection_metric, default_validation_scorer, finite_scores,
                                          generate_sentences, object_queries)


def train_run(profile: Profile, method: str, streams: Sequence[str] | None, seed: int, run_dir: str | Path,
              data: RunData | None = None, *, options: TrainOptions | None = None) -> dict[str, Any]:
    """Train ``method`` with ``streams`` (None = the profile's) and ``seed`` into ``run_dir``; return the summary.

    ``data`` defaults to :func:`prepare_run_data` of the profile; ``options`` (:class:`TrainOptions`, default
    all defaults) says how the run runs. ``options.score_fn(candidates, references)`` scores
    validation (default :func:`default_validation_scorer`). With ``options.resume`` (default) an existing
    ``run_dir/last.pt`` is continued, after checking it was made by the same configuration (else
    :class:`CheckpointError`); a finished run returns its summary without training. ``options.deterministic``
    (default: on CPU) turns on ``torch.use_deterministic_algorithms`` for the run. ``options.step_hook(step)`` is
    called after each step's checkpointing, on every rank, with the (unwrapped) model (tests use it to slow a run
    down and to read each rank's weights).
    """
    opts = options or TrainOptions()
    run_dir = Path(run_dir)
    checkpoint_every, log_every = opts.checkpoint_every, opts.log_every
    if checkpoint_every is None:
        checkpoint_every = profile.train.checkpoint_every_steps
    if checkpoint_every < 1 or log_every < 1:
        raise ValueError(f"checkpoint_every and log_every must be >= 1, got {checkpoint_every}, {log_every}")
    ctx = init_distributed(opts.device or profile.train.device)
    dev = resolve_device(opts.device or profile.train.device, ctx.local_rank)
    if ctx.is_main:       # a run writes only into a run folder of ours or a new one (crt_core.folders)
        claim_folder(run_dir, "run", "--run-dir", legacy=is_older_run_folder)
    with run_lock(run_dir, enabled=ctx.is_main):      # one process per run folder (crt_core.training.runlock)
        if data is None:
            data = prepare_run_data(profile, device=str(dev))
        if not data.valid:
            raise ValueError("the valid split is empty: nothing to select a checkpoint on")
        deterministic = dev.type == "cpu" if opts.deterministic is None else opts.deterministic
        previous_det, previous_threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
        torch.use_deterministic_algorithms(deterministic)
        if profile.train.threads and dev.type == "cpu":     # part of the fingerprint: reductions depend on it
            torch.set_num_threads(profile.train.threads)
        try:
            run = _Run(profile, method, streams, seed, run_dir, data, dev, ctx, opts)
            if not opts.resume and ctx.is_main:
                remove_stale_outputs(run_dir)        # --restart: no metrics of the previous run survive
            finished = run.restore() if opts.resume else None
            if finished is not None:
                return finished
            return run.train(checkpoint_every, log_every, opts.progress and ctx.is_main, opts.step_hook)
        finally:
            torch.use_deterministic_algorithms(previous_det)
            torch.set_num_threads(previous_threads)
            if ctx.owns_group:
                dist.destroy_process_group()


class _Run:
    """One run's model, optimiser, batches and bookkeeping, and the four things the loop does with them:
    restore, step, validate and checkpoint."""

    def __init__(self, profile: Profile, method: str, streams: Sequence[str] | None, seed: int, run_dir: Path,
                 data: RunData, dev: torch.device, ctx: DistContext, options: TrainOptions) -> None:
        self.profile, self.method, self.seed, self.run_dir = profile, method, seed, run_dir
        self.data, self.dev, self.ctx, self.eval_batch_size = data, dev, ctx, options.eval_batch_size
        check_plateau_config(profile.train)
        self.model_cfg = run_model_config(profile, method, streams, data)
        self.epochs = epochs_for(profile.train, method)
        self.train_samples = subset_samples(samples_of(data.train), max_train_samples(profile.train, method), seed)
        global_batch = profile.train.batch_size * ctx.world_size
        padded = math.ceil(len(self.train_samples) / ctx.world_size) * ctx.world_size
        train_cfg = self.train_cfg = run_train_config(profile.train, method,
                                                      self.epochs * math.ceil(padded / global_batch),
                                                      sees_target=sees_target(method, self.model_cfg.streams))
        self.eval_interval = eval_interval(train_cfg, padded)
        self.run_profile = dataclasses.replace(profile, model=self.model_cfg, train=train_cfg)
        self.bf16, self.bf16_note = resolve_bf16(train_cfg.bf16, dev)
        run_config = {
            "profile": self.run_profile.to_dict(), "method": method, "streams": list(self.model_cfg.streams),
            "seed": seed, "epochs": self.epochs, "schedule": schedule_record(train_cfg),
            "world_size": ctx.world_size, "train_samples": len(self.train_samples),
            "inputs": list(model_inputs(self.model_cfg)),
            "data_fingerprint": data_fingerprint(self.train_samples, data.vocab),
        }
        self.fingerprint = run_fingerprint(run_config)

        seed_everything(seed)
        self.model = build_model(self.model_cfg).to(dev)
        # fused: one kernel for all parameters instead of torch's per-tensor loop, 7% of a default CRT step on one
        # AVX2 core (crt bench [9]); the same update up to float rounding
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=learning_rate(train_cfg, 1),
                                          betas=tuple(train_cfg.betas), fused=dev.type in ("cpu", "cuda"))
        self.ema = WeightEMA(self.model, train_cfg.weight_ema) if train_cfg.weight_ema else None
        train_store = labelled_store(data.store, data.train, self.model_cfg)   # auxiliary objectives' labels
        self.batches = TrainingData.from_scenes(train_store, data.vocab, data.train, self.train_samples,
                                                train_cfg.batch_size, seed, rank=ctx.rank,
                                                world_size=ctx.world_size)
        self.batches.with_grid = self.model.needs_grid
        if ctx.rank > 0:   # different dropout masks per rank; the weights come from rank 0 through DDP's broadcast
            torch.manual_seed(seed + 104729 * ctx.rank)
        self.state = RunState(next_eval_at=self.eval_interval if self.eval_interval > 0 else -1)
        self.last_path, self.best_path = run_dir / "last.pt", run_dir / "best.pt"
        self.resumed_from: int | None = None
        self.last_written_at = time.monotonic()
        self.score_fn, self.scorer_note = options.score_fn, None
        if options.score_fn is None and ctx.is_main:
            self.score_fn, _, self.scorer_note = default_validation_scorer()
        self.queries, self.references = object_queries(data.valid), references_of(data.valid)

    # ---------------------------------------------------------------------------------------------- restore
    def restore(self) -> dict[str, Any] | None:
        """Continue from ``last.pt`` when there is one; a finished run's summary when it has finished."""
        if not self.last_path.exists():
            return None
        ckpt = load_checkpoint(self.last_path, map_location="cpu")
        check_same_run(self.last_path, ckpt, self.fingerprint)
        if ckpt.get("finished") and (self.run_dir / "summary.json").is_file():
            return read_json((self.run_dir / "summary.json"))
        try:
            self.model.load_state_dict(ckpt["model"])
            if self.ema is not None:
                self.ema.load_state_dict(ckpt["ema"])
            self.optimizer.load_state_dict(ckpt["optimizer"])
            self.batches.load_state_dict(ckpt["data"])
            self.state = RunState(**ckpt["run_state"])
            rng = ckpt["rng"]
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise CheckpointError(f"{self.last_path}: cannot resume from it ({type(err).__name__}: {err})") from None
        if len(rng) != self.ctx.world_size:
            raise CheckpointError(f"{self.last_path}: field 'rng': {len(rng)} ranks saved, world size is "
                                  f"{self.ctx.world_size}")
        restore_rng_states(rng[self.ctx.rank], source=str(self.last_path))
        self.resumed_from = self.state.step
        return None

    # ------------------------------------------------------------------------------------------------ train
    def train(self, checkpoint_every: int, log_every: int, progress: bool,
              step_hook: StepHook | None) -> dict[str, Any]:
        if self.resumed_from is None and self.ctx.is_main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            described = {**self.fingerprint, "device": str(self.dev), "bf16": self.bf16,
                         "data_provenance": display_paths(self.data.provenance)}   # no machine paths
            atomic_write_text(self.run_dir / "config.json",
                              json.dumps(described, indent=1, sort_keys=True, default=str))
        net: torch.nn.Module = self.model
        if self.ctx.enabled:
            net = DDP(self.model, device_ids=[self.dev.index] if self.dev.type == "cuda" else None,
                      find_unused_parameters=True)
        state, batches, train_cfg = self.state, self.batches, self.train_cfg
        total_steps = self.epochs * batches.steps_per_epoch()
        if train_cfg.max_steps is not None:
            total_steps = min(total_steps, train_cfg.max_steps)
        bar = tqdm(total=total_steps, initial=state.step, disable=not progress,
                   desc=f"{self.method} seed {self.seed}", dynamic_ncols=True)
        t_start, steps_here = time.perf_counter(), 0
        net.train()
        postfix_every = max(1, log_every)
        while batches.epoch < self.epochs and state.stop_reason is None:
            if batches.order is None:
                batches.start_epoch()
            while not batches.epoch_done():
                with stage(TRAINING_STEPS):
                    loss_value, lr = self.step(net)
                if state.step % log_every == 0:
                    self.flush_loss_window()
                if 0 < state.next_eval_at <= state.samples_seen:
                    self.validate()
                    while state.next_eval_at <= state.samples_seen:
                        state.next_eval_at += self.eval_interval
                if state.step % checkpoint_every == 0 or self.checkpoint_due_by_time():
                    self.write_last(finished=False)
                steps_here += 1
                bar.update(1)
                if state.step % postfix_every == 0:   # formatting the bar every step costs ~1 ms
                    bar.set_postfix(loss=f"{loss_value:.3f}", lr=f"{lr:.2e}", refresh=False)
                if step_hook is not None:
                    step_hook(state.step, self.model)
                if train_cfg.max_steps is not None and state.step >= train_cfg.max_steps:
                    state.stop_reason = "max_steps"      # a bounded run (dry runs, GPU checks)
                if state.stop_reason is not None:
                    break
            if state.stop_reason is None:
                batches.end_epoch()
        bar.close()
        seconds = time.perf_counter() - t_start
        self.flush_loss_window()
        if state.last_eval_step != state.step:
            self.validate()
        if state.stop_reason is None:
            state.stop_reason = "epoch_cap"
        self.write_last(finished=True)
        with averaged_weights(self.ema, self.model):     # the final weights: the moving average's, when kept
            self.average_best_and_final()
        self.calibrate_plan()
        return self.write_summary(seconds, steps_here)

    def average_best_and_final(self) -> None:
        """With ``train.average_best_last``: the average of ``best.pt``'s and the final weights (:mod:`.weight_average`)
        becomes ``best.pt`` when this loop's validation scores it above the best point (the outcome in the summary)."""
        self.best_last_average = None
        if not self.train_cfg.average_best_last or not self.ctx.is_main or not self.best_path.is_file():
            return
        best = load_checkpoint(self.best_path, map_location="cpu")
        final = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        self.model.load_state_dict(average_states(best["model"], final))
        _, result = self.score_valid()
        value, best_value = float(result[self.state.selection_metric]), self.state.best_value
        if value > best_value:
            save_checkpoint(self.best_path, {**{k: v for k, v in best.items() if k != "format"},
                                             "model": self.model.state_dict(), "value": value,
                                             "scores": finite_scores(result), "averaged_with_final": True})
        self.model.load_state_dict(final)
        self.best_last_average = {"value": value, "best_value": best_value, "kept": value > best_value}

    def calibrate_plan(self) -> None:
        """With ``model.crt.spatial_plan``: choose the plan threshold on the valid split with the best checkpoint's
        weights (:func:`~crt_core.training.labelled_batches.plan_threshold_on_valid`) and store it in
        ``best.pt``'s config, so every decoding of the run uses it; the choice goes into the summary."""
        self.plan_calibration = None
        if not self.model_cfg.crt.spatial_plan or not self.ctx.is_main or not self.best_path.is_file():
            return
        ckpt = load_checkpoint(self.best_path, map_location="cpu")
        model = build_model(self.model_cfg)
        model.load_state_dict(ckpt["model"])
        self.plan_calibration = plan_threshold_on_valid(model, self.data.store, self.data.valid)
        ckpt["config"]["model"]["crt"]["plan_threshold"] = self.plan_calibration["threshold"]
        save_checkpoint(self.best_path, {k: v for k, v in ckpt.items() if k != "format"})

    def step(self, net: torch.nn.Module) -> tuple[float, float]:
        """One optimiser step on the next batch → (loss, lr)."""
        state, train_cfg = self.state, self.train_cfg
        feats, tokens_in, tokens_out, n_global = self.batches.next_batch()
        feats, tokens_in, tokens_out = feats.to(self.dev), tokens_in.to(self.dev), tokens_out.to(self.dev)
        state.step += 1
        lr = learning_rate(train_cfg, state.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        with autocast_context(self.dev, self.bf16):
            out = net(feats, tokens_in)
        cap = caption_loss(out.logits, tokens_out, train_cfg.label_smoothing)
        loss = cap + out.aux_loss.float()
        if not torch.isfinite(loss):
            raise FloatingPointError(f"step {state.step} (epoch {self.batches.epoch}): loss is "
                                     f"{float(loss.detach())} (caption {float(cap.detach())}, aux "
                                     f"{float(out.aux_loss.detach())})")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if train_cfg.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), train_cfg.grad_clip)
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update(self.model)
        state.samples_seen += n_global
        loss_value = float(loss.detach())
        state.loss_window.append([loss_value, float(cap.detach()), float(out.aux_loss.detach())])
        return loss_value, lr

    # ----------------------------------------------------------------------------- validate and checkpoint
    @stage(VALIDATION)        # its scoring and best.pt are timed apart, as "scoring" and "checkpoints"
    def validate(self) -> None:
        """Decode and score the valid split; keep ``best.pt`` when the selection metric improves. With
        ``train.weight_ema`` the weights validated and kept are the moving average's."""
        with averaged_weights(self.ema, self.model):
            self.validate_weights()

    def validate_weights(self) -> None:
        state = self.state
        if self.ctx.is_main:
            t0 = time.perf_counter()
            candidates, result = self.score_valid()
            metric = choose_selection_metric(result)
            if state.selection_metric is None:
                state.selection_metric = metric
                state.selection_note = self.scorer_note or getattr(result, "spice_status", None) or (
                    "SPICE not in the validation scores" if metric != "SPICE" else None)
            elif metric != state.selection_metric:
                raise RuntimeError(f"validation at step {state.step}: selection metric changed from "
                                   f"{state.selection_metric} to {metric} (SPICE stopped or started working)")
            value = float(result[metric])
            if not math.isfinite(value):
                raise FloatingPointError(f"validation at step {state.step}: {metric} is {value}")
            record = {"step": state.step, "epoch": round(self.batches.progress(), 6), "samples": state.samples_seen,
                      "selection_metric": metric, "value": value, "scores": finite_scores(result),
                      "distinct": len(set(candidates.values())), "seconds": round(time.perf_counter() - t0, 3)}
            if value > state.best_value:
                state.best_value, state.best_step = value, state.step
                state.best_epoch, state.evals_since_best = record["epoch"], 0
                record["best"] = True
                save_checkpoint(self.best_path, {"config": self.run_profile.to_dict(), "run_config": self.fingerprint,
                                                 "model": self.model.state_dict(), "step": state.step,
                                                 "selection_metric": metric, "value": value,
                                                 "scores": finite_scores(result)})
            else:
                state.evals_since_best += 1
            state.valid_curve.append(record)
            if patience_exhausted(self.train_cfg, len(state.valid_curve), state.evals_since_best):
                state.stop_reason = "patience"
        state.stop_reason = broadcast_object(self.ctx, state.stop_reason)
        state.last_eval_step = state.step
        barrier(self.ctx)

    def score_valid(self) -> tuple[dict[str, str], Any]:
        """The current weights' greedy sentences for the valid objects and their scores (the selection rule)."""
        candidates = generate_sentences(self.model, self.data.store, self.data.vocab, self.queries,
                                        self.profile.decode, self.dev, batch_size=self.eval_batch_size,
                                        beam=False, autocast_bf16=self.bf16)
        return candidates, self.score_fn(candidates, {k: self.references[k] for k in candidates})

    def checkpoint_due_by_time(self) -> bool:
        """``train.checkpoint_every_minutes`` has passed since the last ``last.pt`` (single-process runs only:
        under DDP the ranks would disagree on the clock; the step interval applies there)."""
        minutes = getattr(self.train_cfg, "checkpoint_every_minutes", None)
        if not minutes or self.ctx.enabled:
            return False
        return time.monotonic() - self.last_written_at >= 60.0 * minutes

    def write_last(self, finished: bool) -> None:
        self.last_written_at = time.monotonic()
        rng = gather_objects(self.ctx, capture_rng_states())
        if self.ctx.is_main:
            save_checkpoint(self.last_path, {
                "config": self.run_profile.to_dict(), "run_config": self.fingerprint,
                "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "ema": None if self.ema is None else self.ema.state_dict(),
                "schedule": {**schedule_record(self.train_cfg), "step": self.state.step},
                "data": self.batches.state_dict(), "rng": rng, "run_state": asdict(self.state),
                "finished": finished})
            write_curves(self.run_dir, self.state)

    def flush_loss_window(self) -> None:
        state = self.state
        if not state.loss_window:
            return
        n = len(state.loss_window)
        means = mean_over_ranks(self.ctx, [sum(w[i] for w in state.loss_window) / n for i in range(3)])
        state.loss_curve.append({"step": state.step, "epoch": round(self.batches.progress(), 6),
                                 "samples": state.samples_seen, "steps": n, "loss": means[0],
                                 "caption_loss": means[1], "aux_loss": means[2],
                                 "lr": self.optimizer.param_groups[0]["lr"]})
        state.loss_window = []

    def write_summary(self, seconds: float, steps_here: int) -> dict[str, Any]:
        state, profile = self.state, self.profile
        summary = {
            "run_dir": display_path(self.run_dir), "method": self.method, "streams": list(self.model_cfg.streams),
            "seed": self.seed, "profile": profile.name, "epochs": self.epochs, "steps": state.step,
            "samples_seen": state.samples_seen, "train_samples": len(self.train_samples),
            "schedule": schedule_record(self.train_cfg), "selection_metric": state.selection_metric,
            "selection_note": state.selection_note,
            "validation_decoding": {"method": "greedy", "max_len": profile.decode.max_len},
            "best_value": state.best_value, "best_step": state.best_step, "best_epoch": state.best_epoch,
            "stop_reason": state.stop_reason, "validations": len(state.valid_curve),
            "eval_every_samples": self.eval_interval, "patience": self.train_cfg.patience,
            "min_evals": self.train_cfg.min_evals, "bf16_note": self.bf16_note,
            "inputs": list(model_inputs(self.model_cfg)),
            "final_valid": state.valid_curve[-1]["scores"] if state.valid_curve else None,
            "device": str(self.dev), "bf16": self.bf16, "world_size": self.ctx.world_size,
            "parameters": self.model.num_parameters(), "resumed_from_step": self.resumed_from,
            "seconds_this_process": round(seconds, 3),
            "seconds_per_step_this_process": round(seconds / steps_here, 5) if steps_here else None,
        }
        if getattr(self, "best_last_average", None) is not None:
            summary["best_last_average"] = self.best_last_average
        if getattr(self, "plan_calibration", None) is not None:
            summary["plan_threshold_valid"] = self.plan_calibration
        if self.model_cfg.crt.relations == "learned":   # the pairwise objective's held-out AUC (final weights)
            summary["same_kind_auc_valid"] = same_kind_auc(self.model, self.data.store, self.data.valid)
        if self.ctx.is_main:
            atomic_write_text(self.run_dir / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
        barrier(self.ctx)
        return summary

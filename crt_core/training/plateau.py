"""Training to the plateau: how often a run validates, when it stops, and the per-method recipe of a run.

A run validates every :func:`eval_interval` training samples and stops at the first of

- ``"patience"``: ``TrainConfig.patience`` validations in a row without a new best selection metric, once at
  least ``TrainConfig.min_evals`` validations were made (so a run is never judged on fewer points);
- ``"epoch_cap"``: ``TrainConfig.epochs[method]`` epochs done (the cap; the paper's 10/20/20/30 in ``paper``).

A run that sees no target (SAT, ORT, CRT (a), (b), (d)) takes ``TrainConfig.blind_patience`` and
``blind_min_evals`` instead, where set, and a run of a method in ``TrainConfig.method_patience`` /
``method_min_evals`` takes that method's (:func:`stopping_rule`).

The counters live in the loop's ``RunState`` (``evals_since_best``, ``stop_reason``), so a resumed run stops at
exactly the step it would have stopped at without the interruption.

:func:`run_train_config` resolves what depends on the method and the run's length: the schedule
(``TrainConfig.method_schedule``, ORT: Noam as in its released code) and the Noam warm-up
(``warmup_fraction`` of the cap's optimiser steps when set: ORT's released recipe warms up for 20,000 of about
226,000 steps, 30 epochs of COCO at batch 15, i.e. ~9%).
"""
from __future__ import annotations

import dataclasses
import math

from crt_core.config import TrainConfig

STOP_REASONS = ("patience", "epoch_cap")


def eval_interval(train_cfg: TrainConfig, samples_per_epoch: int) -> int:
    """Training samples between validations: ceil(samples_per_epoch / evals_per_epoch) when evals_per_epoch > 0,
    else ``eval_every_samples``; <= 0 means only the final validation (returned as 0)."""
    if train_cfg.evals_per_epoch and train_cfg.evals_per_epoch > 0:
        return max(1, math.ceil(samples_per_epoch / float(train_cfg.evals_per_epoch)))
    return max(0, int(train_cfg.eval_every_samples))


def stopping_rule(train_cfg: TrainConfig, sees_target: bool, method: str = "") -> TrainConfig:
    """``train_cfg`` with the run's own ``patience`` and ``min_evals``: ``blind_patience`` / ``blind_min_evals``
    (where set) for a run that does not see the target, ``method_patience[method]`` /
    ``method_min_evals[method]`` (where set) for one of ``method`` that does."""
    if not sees_target:
        if train_cfg.blind_patience is not None:
            train_cfg = dataclasses.replace(train_cfg, patience=int(train_cfg.blind_patience))
        if train_cfg.blind_min_evals is not None:
            train_cfg = dataclasses.replace(train_cfg, min_evals=int(train_cfg.blind_min_evals))
        return train_cfg
    if method in (train_cfg.method_patience or {}):
        train_cfg = dataclasses.replace(train_cfg, patience=int(train_cfg.method_patience[method]))
    if method in (train_cfg.method_min_evals or {}):
        train_cfg = dataclasses.replace(train_cfg, min_evals=int(train_cfg.method_min_evals[method]))
    return train_cfg


def run_train_config(train_cfg: TrainConfig, method: str, cap_steps: int, sees_target: bool = True) -> TrainConfig:
    """The run's TrainConfig: the method's schedule and, for Noam with ``warmup_fraction``, the warm-up in steps
    of this run's cap (at least 1); for a run that does not see the target (``sees_target`` False,
    :func:`crt_core.config.sees_target`), ``blind_patience`` and ``blind_min_evals`` in place of ``patience`` and
    ``min_evals`` where they are set."""
    train_cfg = stopping_rule(train_cfg, sees_target, method)
    schedule = dict(train_cfg.method_schedule or {}).get(method, train_cfg.schedule)
    warmup = train_cfg.warmup
    if schedule == "noam" and train_cfg.warmup_fraction is not None:
        if not 0 < train_cfg.warmup_fraction <= 1:
            raise ValueError(f"train.warmup_fraction must be in (0, 1] or null, got {train_cfg.warmup_fraction}")
        warmup = max(1, round(train_cfg.warmup_fraction * cap_steps))
    return dataclasses.replace(train_cfg, schedule=schedule, warmup=int(warmup))


def check_plateau_config(train_cfg: TrainConfig) -> None:
    if train_cfg.patience is not None and int(train_cfg.patience) < 1:
        raise ValueError(f"train.patience must be >= 1 or null, got {train_cfg.patience}")
    if int(train_cfg.min_evals) < 0:
        raise ValueError(f"train.min_evals must be >= 0, got {train_cfg.min_evals}")
    if train_cfg.evals_per_epoch is not None and float(train_cfg.evals_per_epoch) < 0:
        raise ValueError(f"train.evals_per_epoch must be >= 0, got {train_cfg.evals_per_epoch}")


def patience_exhausted(train_cfg: TrainConfig, evals_done: int, evals_since_best: int) -> bool:
    """True when the run should stop on its patience rule after a validation."""
    if train_cfg.patience is None:
        return False
    return evals_done >= int(train_cfg.min_evals) and evals_since_best >= int(train_cfg.patience)

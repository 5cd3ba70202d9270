"""``crt train``, ``crt evaluate``, ``crt scst`` and ``crt grid``: one run, its self-critical fine-tuning, or the
experiment grid, from the command line.

Configuration is a profile plus ``--set section.key=value`` overrides (``--set model.d_model=64``); the
notebooks and the grid call the same functions (:mod:`crt_core.training`, :mod:`crt_core.experiments.grid`).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from crt_core.cli.types import non_negative_float, non_negative_int, positive_float, positive_int, shard
from crt_core.config import ABLATIONS, METHODS, apply_overrides, get_profile
from crt_core.errors import InputNotFound, UserError, checked_folder
from crt_core.evaluation.java import java_timeout
from crt_core.evaluation.meteor_server import shared_meteor_wanted
from crt_core.evaluation.units import UNITS
from crt_core.experiments.grid import RunSpec, grid, run_grid, take_shard
from crt_core.experiments.scst_runs import SCST_DIR, scst_run
from crt_core.experiments.variants import VARIANTS, variant_profile
from crt_core.training import TrainOptions, evaluate_run, train_run
from crt_core.training.evaluate import metrics_file_name
from crt_core.training.distributed import resolve_device
from crt_core.training.scst import ScstConfig


def _profile(args: argparse.Namespace):
    return apply_overrides(get_profile(args.profile), args.set)


def _check_environment(args: argparse.Namespace, device: str | None = None) -> None:
    """``--device`` (else ``device``, the profile's) and the Java settings (``$CRT_JAVA_TIMEOUT``,
    ``$CRT_METEOR_SERVER``) a command scores with, checked before any work (a bad value would otherwise fail after
    training or decoding)."""
    device = getattr(args, "device", None) or device
    if device:
        resolve_device(device)
    java_timeout()
    shared_meteor_wanted()


def _check_train_options(args: argparse.Namespace) -> None:
    """The ablation conditions (a)-(f) and the named variants are CRT's: refuse them with another method (they
    would be ignored; a baseline's run is condition g, all the inputs it can see)."""
    if args.method != "crt" and args.condition not in (None, "g"):
        raise UserError(f"--condition {args.condition}: the ablation conditions are CRT's; --method {args.method} "
                        f"always sees all its inputs (its run is condition g): drop --condition")
    if args.method != "crt" and args.variant:
        raise UserError(f"--variant {args.variant}: the named variants are CRT's; --method {args.method} has none")


def cmd_train(args: argparse.Namespace) -> int:
    _check_train_options(args)
    profile = _profile(args)
    _check_environment(args, profile.train.device)
    spec = RunSpec(args.method, args.condition or "g", args.seed, args.variant or "")
    run_dir = Path(args.run_dir) if args.run_dir else Path("results/runs") / spec.run_id(profile.name)
    streams = spec.streams if args.method == "crt" else None
    summary = train_run(variant_profile(profile, spec.variant), args.method, streams, args.seed, run_dir,
                        options=TrainOptions(progress=not args.quiet, resume=not args.restart, device=args.device))
    print(json.dumps({k: summary[k] for k in ("run_dir", "steps", "best_step", "best_value", "selection_metric")
                      if k in summary}, indent=1))
    return 0


def cmd_scst(args: argparse.Namespace) -> int:
    run_dir = checked_folder(args.run_dir, "run folder")
    _check_environment(args)
    if args.listener and not args.listener_weight > 0:
        raise UserError(f"--listener {args.listener}: the reward listener is used only with --listener-weight > 0 "
                        f"(got {args.listener_weight:g}); give both, or neither")
    listener = args.listener or (str(run_dir / SCST_DIR / "reward_listener.pt") if args.listener_weight > 0 else None)
    cfg = ScstConfig(epochs=args.epochs, samples=args.samples, lr=args.lr, listener_weight=args.listener_weight,
                     listener=listener, seed=args.seed, baseline=args.baseline)
    metrics = scst_run(run_dir, cfg, device=args.device, progress=not args.quiet)
    print(json.dumps({k: metrics.get(k) for k in ("CIDEr-D", "BLEU4", "unique_id_share", "spatial_share_lookalike",
                                                   "spatial_share_other", "best_epoch", "train_seconds")}, indent=1))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    run_dir = checked_folder(args.run_dir, "run folder")
    _check_environment(args)
    ckpt = run_dir / args.checkpoint
    if not ckpt.is_file():
        raise InputNotFound(f"{ckpt}: checkpoint not found (checkpoints are not committed; train the run with "
                         f"`crt train`, or pass --checkpoint)")
    out_dir = Path(args.out) if args.out else ckpt.parent
    out = evaluate_run(run_dir, split=args.split, checkpoint=args.checkpoint, device=args.device, out_dir=out_dir,
                       unit=args.unit)
    print(f"# {args.unit} unit ({out['samples']} samples): metrics written to "
          f"{out_dir / metrics_file_name(args.split, args.unit)}")
    print(json.dumps({k: out[k] for k in ("split", "unit", "samples", "checkpoint", "step", "metrics",
                                          "spice_status")}, indent=1))
    return 0


def cmd_grid(args: argparse.Namespace) -> int:
    profile = _profile(args)
    _check_environment(args, profile.train.device)
    specs = grid(profile, methods=tuple(args.method or METHODS), conditions=tuple(args.condition or ABLATIONS),
                 variants=tuple(args.variant or ()))
    if args.condition:      # restrict: (g) only when asked for
        specs = [s for s in specs if s.condition in args.condition or s.variant]
    if args.shard:
        specs = take_shard(specs, *args.shard)
    print(f"{len(specs)} runs in this shard")
    df = run_grid(profile, specs, results_dir=args.results, progress=not args.quiet)
    print(df.to_string(max_cols=12))
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", choices=["smoke", "default", "paper"])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, e.g. train.lr=1e-4 or model.d_model=64 (repeatable)")


def add_run_commands(sub) -> None:
    p = sub.add_parser("train", help="train one run (method × ablation condition × seed); resumes if interrupted")
    _common(p)
    p.add_argument("--method", default="crt", choices=list(METHODS))
    p.add_argument("--condition", default=None, choices=list(ABLATIONS),
                   help="ablation (a)-(g), default g; CRT only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variant", default=None, choices=sorted(VARIANTS),
                   help="a named CRT variant (ours, not the paper's): " + "; ".join(
                       f"{v.name}: {v.description}" for v in VARIANTS.values()))
    p.add_argument("--run-dir", default=None, help="default results/runs/<profile>_<method>_<condition>_s<seed>")
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:1 … (default: the profile's, auto)")
    p.add_argument("--restart", action="store_true", help="ignore an existing last.pt (default: resume from it)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="decode a split with a run's checkpoint and score it")
    p.add_argument("run_dir")
    p.add_argument("--split", default="test", choices=["train", "valid", "test"])
    p.add_argument("--checkpoint", default="best.pt",
                   help="file name in RUN_DIR, or a path to another run's checkpoint (then the metrics are written "
                        "beside that checkpoint, not into RUN_DIR, unless --out)")
    p.add_argument("--out", default=None, metavar="DIR", help="where metrics_<split>.json and predictions go "
                                                              "(default: the checkpoint's folder)")
    p.add_argument("--device", default=None)
    p.add_argument("--unit", default="object", choices=list(UNITS),
                   help="scoring unit: object = one sentence per test object against all its instructions "
                        "(default); instruction = one sample per test instruction, scored against it alone")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("scst", help="fine-tune a finished run with self-critical training (ours, not the "
                                    "paper's); writes RUN/scst/")
    p.add_argument("run_dir", help="a finished run folder (results/runs/<run-id>) with best.pt")
    p.add_argument("--epochs", type=non_negative_int, default=ScstConfig.epochs)
    p.add_argument("--samples", type=positive_int, default=ScstConfig.samples, help="sampled sentences per object")
    p.add_argument("--lr", type=positive_float, default=ScstConfig.lr)
    p.add_argument("--listener-weight", type=non_negative_float, default=ScstConfig.listener_weight,
                   help="lambda of the listener's probability of the true target in the reward (0: CIDEr-D only)")
    p.add_argument("--listener", default=None, help="reward listener checkpoint (trained on train if missing; "
                                                    "default RUN/scst/reward_listener.pt)")
    p.add_argument("--baseline", choices=("greedy", "mean"), default=ScstConfig.baseline,
                   help="greedy: the greedy sentence's reward (Rennie et al.); mean: the other samples' mean (Luo 2020)")
    p.add_argument("--seed", type=int, default=ScstConfig.seed)
    p.add_argument("--device", default=None)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_scst)

    p = sub.add_parser("grid", help="the experiment grid (method × condition × seed); finished runs are skipped")
    _common(p)
    p.add_argument("--method", action="append", choices=list(METHODS), help="restrict (repeatable)")
    p.add_argument("--condition", action="append", choices=list(ABLATIONS),
                   help="restrict to these conditions (repeatable); (g) runs only when named")
    p.add_argument("--variant", action="append", choices=sorted(VARIANTS),
                   help="add a named CRT variant's runs, condition (g), every seed (repeatable; ours)")
    p.add_argument("--shard", type=shard, default=None, metavar="I/N",
                   help="run every N-th spec starting at I (1-based)")
    p.add_argument("--results", default="results/runs")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_grid)

"""The ``crt`` command: the paper's experiments, the data tools and ``crt generate`` (see README.md).
``--debug`` anywhere on the line shows the traceback of any error. Exit codes:"""
from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path
from typing import Any

import torch

from crt_core.bench.suite import format_benchmarks, run_benchmarks
from crt_core.cli.failures import classify
from crt_core.cli.human import add_human_commands
from crt_core.cli.runs import add_run_commands
from crt_core.cli.types import (finite_float, int_at_least, non_negative_float, non_negative_int, positive_int,
                                probability_mass)
from crt_core.config import BEAM_SIZE, MAX_LEN, PAPER_SCALE, apply_overrides, get_profile, paper_scale_data
from crt_core.data.loading import load_scenes
from crt_core.data.records import DEST_CODES
from crt_core.data.splits import build_splits
from crt_core.data.stats import column_sources_text, dataset_statistics, statistics_table
from crt_core.data.synth import generate_dataset
from crt_core.data.validate import validate_command
from crt_core.decoding.rerank import RerankConfig
from crt_core.errors import EXIT_BUG, EXIT_INTERRUPTED, EXIT_OK, UserError, checked_folder, exit_codes_text
from crt_core.experiments.augment import augment_dataset
from crt_core.experiments.calibration import LOO_MEANING, calibrate_dataset
from crt_core.experiments.export import MODEL_FILE, export_model
from crt_core.experiments.model_folder import CHECKPOINT_HELP
from crt_core.experiments.generate import (Decoding, GenerateError, generate_for_image, load_context_boxes,
                                           load_generator, parse_box)
from crt_core.experiments.listener_runs import check_runs_for_listener, listener_table, load_or_train_listener
from crt_core.jobs.reproduce import run_notebooks
from crt_core.jobs.scale import report_markdown, run_dry_run
from crt_core.models.listener import ListenerConfig
from crt_core.report.tables.calibration_table import calibration_table
from crt_core.training import prepare_run_data
from crt_core.training.distributed import resolve_device

DEBUG_HINT = "this is a bug in crt_core, not in your input: rerun with --debug for the traceback and report it"


def _profile_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", choices=["smoke", "default", "paper"],
                   help="named profile (crt_core.config): smoke (CI), default (2-core CPU), paper (GPU, real data)")


def cmd_data_synth(args: argparse.Namespace) -> int:

    sized = args.profile == "paper-scale" or any(v is not None for v in (args.images, args.width, args.height))
    profile = get_profile("default" if args.profile == "paper-scale" else args.profile)
    if sized:     # PFN-PIC's size (config.paper_scale_data), or the sizes given

        profile.data = paper_scale_data(args.images or PAPER_SCALE["images"], args.width or PAPER_SCALE["width"],
                                        args.height or PAPER_SCALE["height"])
    profile = apply_overrides(profile, args.set)
    out = Path(args.out)
    generate_dataset(out, profile.data, seed=args.seed, progress=not args.quiet)
    scenes = load_scenes(out, "train") + load_scenes(out, "validation")
    print(f"{column_sources_text()}\n{statistics_table(dataset_statistics(scenes)).to_string()}")
    return EXIT_OK


def cmd_data_validate(args: argparse.Namespace) -> int:
    return validate_command(args.dir, langs=tuple(args.lang))


def cmd_data_split(args: argparse.Namespace) -> int:
    profile = apply_overrides(get_profile(args.profile), args.set)
    splits = build_splits(args.dir, profile.data, out_dir=args.out)
    print(json.dumps({"counts": splits.manifest["counts"], "vocabulary": splits.manifest["vocabulary"]}, indent=1))
    return EXIT_OK


def cmd_data_stats(args: argparse.Namespace) -> int:
    train, test = load_scenes(args.dir, "train", lang=args.lang), load_scenes(args.dir, "validation", lang=args.lang)
    stats = {f"{args.lang}.train": dataset_statistics(train), f"{args.lang}.validation": dataset_statistics(test),
             "all": dataset_statistics(train + test)}       # per file, as PFN-PIC's README counts them
    print(json.dumps(stats, indent=1) if args.json else f"{column_sources_text()}\n{statistics_table(stats).to_string()}")
    return EXIT_OK


def cmd_data_calibrate(args: argparse.Namespace) -> int:
    profile = apply_overrides(get_profile(args.profile), args.set)
    cal = calibrate_dataset(args.dir, profile, with_features=not args.no_features, device=args.device)
    if args.json:
        print(json.dumps(cal.to_json(), indent=1))
    else:
        print(calibration_table(cal).to_string())
        print(f"constant sentence (best train CIDEr-D {cal.constant_train_cider:.2f}): {cal.constant!r}\n{LOO_MEANING}")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    result = run_benchmarks(quick=args.quick, record_bf16=not args.no_record)
    print(json.dumps(result, indent=1) if args.json else format_benchmarks(result))
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    if args.dry_run:
        if args.profile != "paper":
            raise UserError("--dry-run is the paper profile's scale check: use --profile paper")

        report = run_dry_run(images=args.images, steps=args.steps, work_dir=args.work, report_dir=args.report_dir,
                             overrides=args.set, tracemalloc=args.tracemalloc)
        print(report_markdown(report))
        print(f"# scale report written to {Path(args.report_dir) / 'scale_report.json'} and .md")
        return EXIT_OK

    return run_notebooks(profile=args.profile, only=args.only, out_dir=args.out, job_started=args.job_started)


def cmd_export_model(args: argparse.Namespace) -> int:
    manifest = export_model(args.run_dir, args.out, checkpoint=args.checkpoint, data_dir=args.data,
                            weights_dtype=args.weights_dtype, overwrite=args.overwrite)
    print(f"wrote {Path(args.out) / MODEL_FILE} ({manifest['method']}, step {manifest['step']}, vocabulary "
          f"{manifest['vocab_size']}) with config.json, vocab.json, export.json and MODEL_CARD.md; try\n"
          f"  crt generate --checkpoint {Path(args.out) / MODEL_FILE} --image IMG --target X,Y,W,H --dest tr")
    return EXIT_OK


def _decoding_from_args(args: argparse.Namespace, default: str) -> "Any":
    if args.sample and args.beam is not None:
        raise UserError("choose one of --beam K and --sample, not both")
    if args.beam is not None and args.beam < 1:
        raise UserError(f"--beam must be >= 1 (1 is greedy), got {args.beam}")
    if getattr(args, "num", 1) != 1 and not (args.sample or default == "sample"):
        raise UserError("--num N needs --sample (greedy and beam search give one sentence)")
    method = "sample" if args.sample else ("beam" if args.beam is not None else default)
    rerank = None
    if args.rerank:
        try:
            rerank = RerankConfig(rerank_lambda=args.rerank_lambda, rerank_candidates=args.rerank_k,
                                  rerank_samples=args.rerank_samples, top_p=args.top_p, max_len=args.max_len,
                                  seed=args.seed, rerank_listener=args.rerank)
        except ValueError as err:
            raise UserError(f"--rerank: {err}") from None
    beam_size = args.beam if args.beam is not None else BEAM_SIZE
    return Decoding(method=method, beam_size=beam_size, top_p=args.top_p, num=getattr(args, "num", 1),
                    max_len=args.max_len, seed=args.seed, rerank=rerank)


def cmd_generate(args: argparse.Namespace) -> int:

    if args.dest not in DEST_CODES:
        raise UserError(f"--dest: {args.dest!r} is not one of {'|'.join(DEST_CODES)}")
    if args.context and args.no_context:
        raise UserError("choose one of --context BOXES.json and --no-context, not both")
    if args.data is not None:
        checked_folder(args.data, "--data dataset folder")
    _set_threads(args)
    try:
        decoding = _decoding_from_args(args, "greedy")
        target = parse_box(args.target, "--target")
        context = load_context_boxes(args.context) if args.context else ([] if args.no_context else None)
        gen = load_generator(args.checkpoint, data_dir=args.data, device=args.device)
        if args.attention and gen.method not in ("crt", "ort"):
            raise UserError(f"--attention: a {gen.method.upper()} checkpoint has no attention over regions "
                            f"(CRT and ORT only)")
        result = generate_for_image(gen, args.image, target, args.dest, context=context, decoding=decoding,
                                    data_dir=args.data, with_attention=args.attention)
    except GenerateError as err:
        raise UserError(str(err)) from None
    if args.json:
        print(json.dumps(result, indent=1))
        return EXIT_OK
    print(f"# {result['method']} from {result['checkpoint']} ({result['decoding']['method']}); "
          f"context: {result['context_source']}; bins: {result['bins_source']}")
    for sentence in result["sentences"]:
        print(sentence)
    if args.attention and result.get("attention"):
        att = result["attention"]
        print(f"# attention (greedy: {att['sentence']!r}), top region per word:")
        for word, row in zip(att["tokens"], att["weights"]):
            best = max(range(len(row)), key=row.__getitem__)
            print(f"#   {word:>12s}  {att['regions'][best]} ({row[best]:.2f})")
    return EXIT_OK


def cmd_augment(args: argparse.Namespace) -> int:
    if args.num < 1:
        raise UserError(f"--num must be >= 1, got {args.num}")
    _set_threads(args)
    try:
        decoding = _decoding_from_args(args, "sample")
        gen = load_generator(args.checkpoint, data_dir=args.data, device=args.device)
        summary = augment_dataset(gen, args.data, args.out, num=args.num, decoding=decoding, split=args.split,
                                  progress=not args.quiet, max_images=args.max_images)
    except GenerateError as err:
        raise UserError(str(err)) from None
    print(f"wrote {summary['out']}: {summary['kept']} instructions kept of {summary['generated']} generated for "
          f"{summary['queries']} (object, destination) queries; dropped {summary['duplicates']} duplicates and "
          f"{summary['dropped_destination']} whose parsed destination disagreed "
          f"({100 * summary['dropped_share']:.1f}%); {summary['empty_queries']} queries kept nothing")
    return EXIT_OK


def cmd_listener(args: argparse.Namespace) -> int:

    if args.results:
        checked_folder(args.results, "--results runs folder")
    profile = apply_overrides(get_profile(args.profile), args.set)
    data = prepare_run_data(profile)
    if args.results:
        check_runs_for_listener(args.results, profile, data)    # before a listener is trained
    listener, report = load_or_train_listener(profile, data, ListenerConfig(epochs=args.epochs, seed=args.seed),
                                              progress=True)
    print(json.dumps({k: report[k] for k in ("train_examples", "valid", "test_references", "chance_test")},
                     indent=1))
    if args.results:
        print(listener_table(args.results, profile, data=data, listener=listener).to_string())
    return EXIT_OK


def _decoding_args(p: argparse.ArgumentParser, num: bool) -> None:
    p.add_argument("--beam", type=positive_int, default=None, metavar="K", help="beam search with K beams")
    p.add_argument("--sample", action="store_true", help="nucleus sampling (see --top-p)")
    p.add_argument("--top-p", type=probability_mass, default=0.9, help="nucleus mass for --sample (default 0.9)")
    if num:
        p.add_argument("--num", type=positive_int, default=1, help="sentences to sample with --sample (default 1)")
    p.add_argument("--max-len", type=positive_int, default=MAX_LEN,
                   help=f"most words per sentence (default {MAX_LEN})")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--rerank", default=None, metavar="LISTENER.pt",
                   help="listener-reranked decoding with this reranking listener (crt_core.decoding.rerank): the best "
                        "of --rerank-k beams and --rerank-samples nucleus samples by log p + λ log p_listener; with a "
                        "spatial-plan model (the shipped variant) only the candidates that agree with its plan compete")
    p.add_argument("--rerank-lambda", type=non_negative_float, default=1.0, help="λ of the listener term (default 1)")
    p.add_argument("--rerank-k", type=non_negative_int, default=5, help="beam candidates for --rerank (default 5)")
    p.add_argument("--rerank-samples", type=non_negative_int, default=0,
                   help="nucleus-sample candidates for --rerank (default 0)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="torch CPU threads (default: torch's); 1 is much faster on a busy 2-core machine")


def _set_threads(args: argparse.Namespace) -> None:
    """Check ``--threads`` and ``--device`` before any work; set the torch thread count."""
    threads = getattr(args, "threads", None)
    if threads is not None and threads < 1:
        raise UserError(f"--threads must be >= 1, got {threads}")
    if getattr(args, "device", None):
        args.device = str(resolve_device(args.device))
    if threads:
        torch.set_num_threads(threads)


def _add_data_commands(sub: Any) -> None:
    """``crt data``: its subcommands synth, validate, split, stats and calibrate."""
    data = sub.add_parser("data", help="dataset tools: synth, validate, split, stats, calibrate")
    dsub = data.add_subparsers(dest="data_command", required=True)
    _add_data_synth_command(dsub)
    _add_data_check_commands(dsub)


def _add_data_synth_command(dsub: Any) -> None:
    """``crt data synth``."""
    p = dsub.add_parser("synth", help="write the synthetic PFN-PIC (same files and schema as the real one)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--profile", default="default", choices=["smoke", "default", "paper", "paper-scale"],
                   help="named profile's data sizes; paper-scale = PFN-PIC's size (1,180 images: 1,160 en.train "
                        "split 90/10 + 20 test, 1245 x 982 px)")
    p.add_argument("--images", type=int_at_least(3), default=None,
                   help="images in all (paper-scale sizing; 20 are the test)")
    p.add_argument("--width", type=int_at_least(64), default=None, help="image width in px (paper-scale sizing)")
    p.add_argument("--height", type=int_at_least(64), default=None, help="image height in px (paper-scale sizing)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override, e.g. data.train_images=50")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_data_synth)


def _add_data_check_commands(dsub: Any) -> None:
    """``crt data validate``, ``split``, ``stats`` and ``calibrate``."""
    p = dsub.add_parser("validate", help="check every line and image of a PFN-PIC folder; exit 0 clean, 2 not")
    p.add_argument("dir", help="folder with en.train.jsonl, en.validation.jsonl and image_file/")
    p.add_argument("--lang", action="append", default=None, choices=["en", "ja"],
                   help="languages to check (repeatable; default en)")
    p.set_defaults(func=cmd_data_validate)
    p = dsub.add_parser("split", help="split en.train by image into train/valid; write manifest and vocabulary")
    p.add_argument("dir")
    _profile_arg(p)
    p.add_argument("--out", default=None, help="where manifest.json and vocab.json go (default cache/splits/<DIR name>-<hash>/seedN; the dataset folder is never written)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_data_split)
    p = dsub.add_parser("stats", help="dataset statistics beside the real PFN-PIC's published counts",
                        epilog="columns:\n" + column_sources_text(prefix="  "),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir")
    p.add_argument("--lang", default="en", choices=["en", "ja"])
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_data_stats)
    p = dsub.add_parser("calibrate", help="constant sentence, nearest-neighbour copy and human leave-one-out on "
                                          "the test split, beside the paper's ORT and CRT rows")
    p.add_argument("dir")
    _profile_arg(p)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-features", action="store_true", help="skip the nearest-neighbour row (no backbone)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_data_calibrate)


def _add_bench_command(sub: Any) -> None:
    """``crt bench``."""
    p = sub.add_parser("bench", help="speed benchmarks, measured side by side in one run")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--no-record", action="store_true",
                   help="do not save the bf16/fp32 measurement that train.bf16=auto follows on this CPU model")
    p.set_defaults(func=cmd_bench)


def _add_reproduce_command(sub: Any) -> None:
    """``crt reproduce`` (and its ``--dry-run`` scale check)."""
    p = sub.add_parser("reproduce", help="the main job: run the notebooks in order with papermill")
    _profile_arg(p)
    p.add_argument("--only", action="append", default=None, help="run only notebooks whose name contains this")
    p.add_argument("--out", default=None, help="where executed copies go (default results/notebooks for the "
                   "default profile, results/notebooks/<profile> for the others)")
    p.add_argument("--job-started", type=finite_float, default=None, metavar="UNIX_TIME",
                   help="when the whole job started, before its setup (make paper passes it); timing.json and the "
                        "README then give the setup and the total")
    p.add_argument("--dry-run", action="store_true",
                   help="paper profile only: every stage on synthetic PFN-PIC-sized data, --steps steps a run, "
                        "random ResNet-50 weights; writes a scale report (crt_core/jobs/scale.py)")
    p.add_argument("--steps", type=positive_int, default=20, help="--dry-run: optimiser steps per run (default 20)")
    p.add_argument("--images", type=int_at_least(3), default=1180,
                   help="--dry-run: images in all (default 1180, PFN-PIC's)")
    p.add_argument("--work", default="cache/scale", help="--dry-run: data, caches and runs go here")
    p.add_argument("--report-dir", default="results/scale", help="--dry-run: where scale_report.json/.md go")
    p.add_argument("--tracemalloc", action="store_true", help="--dry-run: also the Python heap peak (slower)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="--dry-run: config override")
    p.set_defaults(func=cmd_reproduce)


def _add_export_command(sub: Any) -> None:
    """``crt export-model``."""
    p = sub.add_parser("export-model", help="a run's checkpoint as a self-contained model folder (weights, "
                                            "config, vocabulary, model card) that `crt generate` uses without data")
    p.add_argument("run_dir", metavar="RUN")
    p.add_argument("--out", required=True, metavar="DIR", help="e.g. models/default/")
    p.add_argument("--checkpoint", default="best.pt", help="file name in RUN (default best.pt)")
    p.add_argument("--data", default=None, metavar="DIR", help="the run's dataset when not at its data_root")
    p.add_argument("--weights-dtype", default="float16", choices=("float16", "float32"),
                   help="model.pt's weights: float16 (default; half the size, float32 again on loading) or float32")
    p.add_argument("--overwrite", action="store_true", help="replace a model crt exported to --out before")
    p.set_defaults(func=cmd_export_model)


def _add_generate_command(sub: Any) -> None:
    """``crt generate``."""
    p = sub.add_parser("generate", help="instruction(s) for your own image, target box and destination bin")
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help=CHECKPOINT_HELP)
    p.add_argument("--image", required=True, help="image file (top view; PNG/JPEG)")
    p.add_argument("--target", required=True, metavar="X,Y,W,H", help="target box in pixels (top-left corner, size)")
    p.add_argument("--dest", required=True, help="destination bin: tl|tr|bl|br")
    p.add_argument("--context", default=None, metavar="BOXES.json",
                   help="context boxes: a JSON list of {x,y,width,height} or [x,y,w,h]; with the default "
                        "detector-style context the target box joins them (default: the image's context as in "
                        "training when it is in a PFN-PIC-format dataset, else none)")
    p.add_argument("--no-context", action="store_true", help="use no context regions")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="PFN-PIC-format dataset to look the image up in (default: the checkpoint's data_root)")
    _decoding_args(p, num=True)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--attention", action="store_true", help="include the cross-attention over regions (CRT/ORT)")
    p.set_defaults(func=cmd_generate)


def _add_augment_command(sub: Any) -> None:
    """``crt augment``."""
    p = sub.add_parser("augment", help="export N generated instructions per (object, possible destination) as a "
                                       "PFN-PIC-format dataset folder")
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help=CHECKPOINT_HELP)
    p.add_argument("--data", required=True, metavar="DIR", help="source PFN-PIC-format folder")
    p.add_argument("--out", required=True, metavar="OUT_DIR",
                   help="output folder: en.<split>.jsonl (generated), the other split copied, image_file linked")
    p.add_argument("--num", type=positive_int, default=5, help="instructions sampled per (object, destination)")
    p.add_argument("--split", default="train", choices=["train", "validation"])
    p.add_argument("--max-images", type=positive_int, default=None, help="only the first N images (a quick look)")
    p.add_argument("--quiet", action="store_true")
    _decoding_args(p, num=False)
    p.set_defaults(func=cmd_augment)


def _add_listener_command(sub: Any) -> None:
    """``crt listener``."""
    p = sub.add_parser("listener", help="train (or load) the listener; print its test-reference accuracy, score runs")
    _profile_arg(p)
    p.add_argument("--epochs", type=positive_int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--results", default=None, metavar="RUNS_DIR", help="score every finished run in RUNS_DIR")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_listener)


def build_parser() -> argparse.ArgumentParser:
    """The ``crt`` parser: one builder per command group, in the order ``crt --help`` lists them."""
    parser = argparse.ArgumentParser(prog="crt", description=f"{__doc__}\n{exit_codes_text()}",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (anywhere on the line)")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_data_commands(sub)
    add_run_commands(sub)
    add_human_commands(sub)
    _add_bench_command(sub)
    _add_reproduce_command(sub)
    _add_export_command(sub)
    _add_generate_command(sub)
    _add_augment_command(sub)
    _add_listener_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """One error path: a user error exits 2, an environment failure 3, each with one line and no traceback; any
    other exception is a bug of the library and exits 1 with a one-line hint. ``--debug`` anywhere on the command
    line prints the traceback of any of them."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "lang", "x") is None:
        args.lang = ["en"]
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:
        if debug:
            traceback.print_exc()
        verdict = classify(err)
        if verdict is None:
            print(f"crt: internal error: {type(err).__name__}: {err}", file=sys.stderr)
            print(f"crt: {DEBUG_HINT}", file=sys.stderr)
            return EXIT_BUG
        code, message = verdict
        print(f"crt: error: {message}", file=sys.stderr)
        return code

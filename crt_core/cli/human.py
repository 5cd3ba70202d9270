"""``crt human mos``, ``crt human errors`` and ``crt human import``: the human-evaluation pages and their import
(:mod:`crt_core.report.human.human_pages`, :mod:`crt_core.report.human.human_import`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from crt_core.cli.types import positive_int
from crt_core.errors import UserError
from crt_core.report.human.human_import import import_study
from crt_core.report.human.human_pages import build_error_study, build_mos_study


def _say_written(paths: dict[str, Path], what: str) -> None:
    print(f"wrote {what}: {paths['page']} (give the folder {paths['page'].parent} to the raters; it works "
          f"offline)\nkept the hidden key in {paths['key']} (do not share it); collect the exported CSVs into "
          f"{paths['key'].parent} and run: crt human import {paths['key'].parent}/*.csv")


def cmd_human_mos(args: argparse.Namespace) -> int:
    paths = build_mos_study(args.run, args.out, n=args.n, seed=args.seed, data=args.data, overwrite=args.overwrite,
                            progress=not args.quiet)
    _say_written(paths, "the MOS page")
    return 0


def cmd_human_errors(args: argparse.Namespace) -> int:
    if len(args.run) != 1:
        raise UserError(f"--run: the error annotation takes one run, got {len(args.run)}")
    paths = build_error_study(args.run[0], args.out, n=args.n, seed=args.seed, data=args.data,
                              overwrite=args.overwrite, progress=not args.quiet)
    _say_written(paths, "the error-annotation page")
    return 0


def cmd_human_import(args: argparse.Namespace) -> int:
    result = import_study(args.csv, study_dir=args.study, replace=args.replace)
    for warning in result["warnings"]:
        print(f"crt: warning: {warning}", file=sys.stderr)
    print(result["markdown"])
    print("wrote " + ", ".join(str(p) for p in result["written"]))
    return 0


def add_human_commands(sub) -> None:
    human = sub.add_parser("human", help="human evaluation: MOS and error-annotation pages, and their import")
    hsub = human.add_subparsers(dest="human_command", required=True)
    for name, func, n, text in (("mos", cmd_human_mos, 50, "the blinded MOS page (reference / ABEN / CRT)"),
                                ("errors", cmd_human_errors, 100, "the error-annotation page (STE/MTE/DE/SE/O)")):
        p = hsub.add_parser(name, help=text)
        p.add_argument("--run", action="append", required=True, metavar="RUN_DIR",
                       help="a run folder with predictions.jsonl" + (" (one ABEN and one CRT run)" if name == "mos"
                                                                    else " (the CRT run)"))
        p.add_argument("--out", required=True, metavar="DIR", help="study folder: page/, key.csv, study.json")
        p.add_argument("--n", type=positive_int, default=n, help=f"test items to sample (default {n}, the paper's)")
        p.add_argument("--seed", type=int, default=0, help="sampling and shuffling seed (default 0)")
        p.add_argument("--data", default=None, metavar="DATA_DIR",
                       help="the PFN-PIC-format dataset the runs were tested on (default: the run's own)")
        p.add_argument("--overwrite", action="store_true", help="replace a study already in DIR")
        p.add_argument("--quiet", action="store_true", help="no progress bar (it goes to stderr)")
        p.set_defaults(func=func)
    p = hsub.add_parser("import", help="check the exported CSVs and write the MOS or error table")
    p.add_argument("csv", nargs="+", type=Path, help="the raters' exported CSVs (DIR/*.csv; key.csv is skipped)")
    p.add_argument("--study", default=None, metavar="DIR", help="the study folder (default: the CSVs' folder)")
    p.add_argument("--replace", action="store_true",
                   help="replace the study's current table even if these CSVs lack raters it holds")
    p.set_defaults(func=cmd_human_import)

#!/usr/bin/env python3
"""Build the synthetic PFN-PIC (docs/design.md §4) and print its statistics beside the real dataset's.

    python data_scripts/build_synthetic.py --out data/synthetic-default --profile default --seed 0

Writes OUT/en.train.jsonl, OUT/en.validation.jsonl, OUT/image_file/*.png, OUT/bins.json and
OUT/synthetic_stats.json. The same seed gives byte-identical files. Exit status 0 on success, 2 on bad arguments.
"""
from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder (PFN-PIC layout)")
    ap.add_argument("--profile", default="default", choices=("smoke", "default"),
                    help="sizes from crt_core.config.get_profile(PROFILE).data")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    args = ap.parse_args(argv)

    import pandas as pd

    from crt_core.config import get_profile
    from crt_core.data.stats import statistics_table
    from crt_core.data.synth import generate_dataset

    cfg = get_profile(args.profile).data
    try:
        result = generate_dataset(args.out, cfg, seed=args.seed, progress=not args.no_progress)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    stats = result["stats"]
    print(f"wrote {result['images']} images to {result['out_dir']} in {result['seconds']} s "
          f"({result['images_per_minute']} images/minute)")
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(statistics_table({k: v for k, v in stats.items() if k != "generator"}).to_string())
    for split in ("en.train", "en.validation"):
        syn = stats[split].get("synthetic", {})
        print(f"{split}: spatial share {stats[split]['spatial_share']} ({stats[split]['spatial_source']}), "
              f"ambiguous objects {syn.get('ambiguous_share')}, noise rates {syn.get('noise_rates')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

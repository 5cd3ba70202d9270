"""Hand-made records shared by the tests of generated sentences (tests/test_notebook_sources.py,
tests/test_generated_sentences.py): plain data, no crt_core logic."""
from __future__ import annotations

import pandas as pd

from crt_core.config import ABLATIONS

# a plausible CIDEr-D per ablation condition (a)-(g), seed 0; seed 1 adds 0.4
ABLATION_CIDER = {"a": 16.1, "b": 26.5, "c": 88.9, "d": 29.9, "e": 93.6, "f": 97.1, "g": 93.7}


def ablation_runs(blind_dest_per_seed: float) -> pd.DataFrame:
    """Per-run rows of the ablation grid, two seeds: a condition without the destination stream has destination
    accuracy ``blind_dest_per_seed`` × seed (seed 0 names no bin: coverage 0), one without the target writes
    1 + seed distinct sentences."""
    return pd.DataFrame([{"run_id": f"t_crt_{c}_s{s}", "method": "crt", "condition": c, "seed": s,
                          "CIDEr-D": v + 0.4 * s,
                          "dest_accuracy": 100.0 if "destination" in ABLATIONS[c] else blind_dest_per_seed * s,
                          "dest_coverage": 100.0 if "destination" in ABLATIONS[c] or s else 0.0,
                          "distinct_sentences": 1 + s if "target" not in ABLATIONS[c] else 380 + s, "test_images": 20,
                          "test_objects": 481, "best_epoch": 0.25 * (s + 1)}
                         for c, v in ABLATION_CIDER.items() for s in (0, 1)])

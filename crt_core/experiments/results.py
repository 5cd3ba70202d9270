"""The results store: every finished run's ``metrics.json`` as one table row (:func:`load_results`), and the
mean ± std over seeds (**ddof = 1**, the sample standard deviation, as is usual for "mean ± std of 5 runs") with
a percentile bootstrap interval of the mean (:func:`aggregate`). The layout of a run folder is described in
:mod:`crt_core.experiments.grid`."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from crt_core.evaluation.bootstrap import bootstrap_ci
from crt_core.experiments.variants import SCST_DIR, SCST_SUFFIX, variant_method
from crt_core.paths import read_json


def unit_columns(metrics: dict[str, Any]) -> dict[str, Any]:
    """The instruction-unit scores of a metrics.json as flat columns: ``{"BLEU4@instruction": ...,
    "samples@instruction": N, ...}`` (empty for a run made before the instruction unit was scored)."""
    nested = metrics.get("instruction_unit")
    if not isinstance(nested, dict):
        return {}
    return {f"{k}@instruction": v for k, v in nested.items() if isinstance(v, (int, float)) or v is None}


def load_results(results_dir: str | Path, profile: str | None = None) -> pd.DataFrame:
    """One row per finished run: method, condition, seed, profile and every number in its metrics.json (a run
    fine-tuned by SCST, ``RUN/scst/metrics.json``, is a row of its own: method ``<method>+scst``, run id
    ``<run>/scst``); the
    top-level metrics are in the object unit (column ``unit``), the instruction unit's are the columns
    ``"<metric>@instruction"`` (:func:`unit_columns`; :mod:`crt_core.evaluation.units`)."""
    rows = []
    root = Path(results_dir)
    files = [*((f, False) for f in sorted(root.glob("*/metrics.json"))),
             *((f, True) for f in sorted(root.glob(f"*/{SCST_DIR}/metrics.json")))]
    for metrics_file, fine_tuned in files:
        run_dir = metrics_file.parent.parent if fine_tuned else metrics_file.parent
        run_file = run_dir / "run.json"
        if not run_file.is_file():
            raise FileNotFoundError(f"{run_file}: missing beside {metrics_file}")
        run = read_json(run_file)
        if profile is not None and run.get("profile") != profile:
            continue
        metrics = read_json(metrics_file)
        listener_file = metrics_file.parent / "listener.json"     # written by listener_runs.listener_table
        if listener_file.is_file():
            metrics.update({k: v for k, v in read_json(listener_file).items()
                            if k.startswith("listener_")})
        method = variant_method(run.get("method"), run.get("variant", ""))       # a CRT variant: crt-<name>
        row = {"run_id": f"{run_dir.name}/{SCST_DIR}" if fine_tuned else run_dir.name, "profile": run.get("profile"),
               "method": method + SCST_SUFFIX if fine_tuned else method,       # fine-tuned by SCST: <method>+scst
               "condition": run.get("condition"), "seed": run.get("seed")}
        row.update({k: v for k, v in metrics.items()
                    if isinstance(v, (int, float)) or v is None
                    or k.endswith("_status") or k in ("selection_metric", "stop_reason", "unit")})
        row.update(unit_columns(metrics))
        rows.append(row)
    return pd.DataFrame(rows)


def aggregate(df: pd.DataFrame, metrics: tuple[str, ...], by: tuple[str, ...] = ("method", "condition"),
              ddof: int = 1) -> pd.DataFrame:
    """Mean, std (``ddof``), n and a 95% bootstrap CI per group and metric. A metric with no finite value
    (e.g. SPICE when its jars are absent) stays NaN: it is shown as missing, never as a number."""
    out = []
    for keys, group in df.groupby(list(by), sort=True):
        row = dict(zip(by, keys if isinstance(keys, tuple) else (keys,)))
        row["n"] = len(group)
        for m in metrics:
            vals = pd.to_numeric(group[m], errors="coerce").to_numpy(dtype=float) if m in group else np.array([])
            finite = vals[np.isfinite(vals)]
            row[f"{m} mean"] = float(finite.mean()) if len(finite) else float("nan")
            row[f"{m} std"] = float(finite.std(ddof=ddof)) if len(finite) > ddof else float("nan")
            lo, hi = bootstrap_ci(finite)
            row[f"{m} ci_low"], row[f"{m} ci_high"] = lo, hi
        out.append(row)
    return pd.DataFrame(out)


def format_mean_std(agg: pd.DataFrame, metrics: tuple[str, ...], index: tuple[str, ...] = ("method",),
                    digits: int = 1) -> pd.DataFrame:
    """``mean ± std (n)`` strings per group, "n/a" where a metric has no finite value."""
    rows = {}
    for _, r in agg.iterrows():
        key = " ".join(str(r[i]) for i in index)
        cells = {}
        for m in metrics:
            mean, std = r.get(f"{m} mean"), r.get(f"{m} std")
            if mean is None or not np.isfinite(mean):
                cells[m] = "n/a"
            elif std is None or not np.isfinite(std):
                cells[m] = f"{mean:.{digits}f}"
            else:
                cells[m] = f"{mean:.{digits}f} ± {std:.{digits}f}"
        cells["seeds"] = int(r["n"])
        rows[key] = cells
    return pd.DataFrame(rows).T


def run_dirs(results_dir: str | Path, profile_name: str, finished_only: bool = True) -> list[Path]:
    """Run folders of ``profile_name`` (by their run.json), sorted by name; only finished ones (with
    ``metrics.json``, written last) unless ``finished_only`` is False."""
    out = []
    for run_file in sorted(Path(results_dir).glob("*/run.json")):
        if finished_only and not (run_file.parent / "metrics.json").is_file():
            continue
        if read_json(run_file).get("profile") == profile_name:
            out.append(run_file.parent)
    return out

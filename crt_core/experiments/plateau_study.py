"""Each method's plateau, measured once: one seed, a long run with patience, and where its curve flattens.

:func:`plateau_rows` reads run folders (``summary.json`` and ``curves/valid.jsonl`` of
:func:`crt_core.training.train_run`, or only the curve of a run stopped by hand) and gives one row per run: how
long it trained and why it stopped, its best validation score and epoch, the first epoch within 1% of that best
(:func:`crt_core.evaluation.convergence.plateau_epoch`), what its last epoch gained, and where a profile's
stopping rule (its patience and cap) would have stopped the same curve and what score it would have kept.
:func:`plateau_markdown` writes the table the experiment folder commits.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Mapping

from crt_core.errors import UserError
from crt_core.evaluation.convergence import last_epoch_gain, patience_stop, plateau_epoch
from crt_core.paths import read_json


def _curve(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "curves" / "valid.jsonl"
    if not path.is_file():
        raise UserError(f"{path}: validation curve not found (a run folder of crt train has curves/valid.jsonl)")
    rows = []
    for n, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not raw.strip():
            continue
        try:
            point = json.loads(raw)
        except json.JSONDecodeError as err:
            raise UserError(f"{path}: line {n}: not valid JSON ({err.msg})") from None
        for name in ("epoch", "value"):
            value = point.get(name) if isinstance(point, dict) else None
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"{path}: line {n}: field {name!r} must be a finite number, got {value!r}")
        rows.append(point)
    if not rows:
        raise UserError(f"{path}: no validation point")
    return rows


def plateau_row(label: str, run_dir: str | Path, rule_patience: int, rule_min_evals: int,
                rule_cap: float) -> dict[str, Any]:
    """One run's row: its curve read against the plateau and against the rule (``rule_patience`` validations,
    at least ``rule_min_evals``, at most ``rule_cap`` epochs) the row compares it with."""
    run_dir = Path(run_dir)
    curve = _curve(run_dir)
    summary = read_json(run_dir / "summary.json") if (run_dir / "summary.json").is_file() else {}
    best = max(curve, key=lambda p: p["value"])
    capped = [p for p in curve if p["epoch"] <= rule_cap + 0.01]      # the cap's last validation (epoch 4.004)
    replay = patience_stop(capped, rule_patience, rule_min_evals)
    return {"run": label, "train_samples": summary.get("train_samples"), "validations": len(curve),
            "epochs": round(curve[-1]["epoch"], 2),
            "stop": summary.get("stop_reason", "stopped by hand (curve so far)"),
            "best": round(best["value"], 1), "best_epoch": round(best["epoch"], 2),
            "plateau_epoch": round(plateau_epoch(curve), 2),
            "last_epoch_gain_pct": None if last_epoch_gain(curve) is None else round(100 * last_epoch_gain(curve), 1),
            "rule_stop_epoch": round(replay.epoch, 2), "rule_best": round(replay.best_value, 1),
            "rule_shortfall_pct": (round(100 * (best["value"] - replay.best_value) / best["value"], 1)
                                   if best["value"] > 0 else None)}


COLUMNS = (("run", "run"), ("train_samples", "train samples"), ("epochs", "epochs trained"), ("stop", "stopped on"),
           ("best", "best valid"), ("best_epoch", "at epoch"), ("plateau_epoch", "within 1% from epoch"),
           ("last_epoch_gain_pct", "last epoch gain %"), ("rule_stop_epoch", "rule stops at epoch"),
           ("rule_best", "rule keeps"), ("rule_shortfall_pct", "rule's shortfall %"))


def plateau_rows(runs: Mapping[str, str | Path], rules: Mapping[str, tuple[int, int, float]]) -> list[dict[str, Any]]:
    """A row per ``runs`` label, each compared with ``rules[label]`` = (patience, min_evals, cap epochs)."""
    return [plateau_row(label, path, *rules[label]) for label, path in runs.items()]


def plateau_markdown(rows: list[dict[str, Any]], metric: str, rule_text: str) -> str:
    """The rows as a Markdown table, its columns named, the metric and the compared rule said above it."""
    head = "| " + " | ".join(name for _, name in COLUMNS) + " |"
    lines = [f"Validation {metric}, one seed (0). The rule compared: {rule_text}.", "", head,
             "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join("n/a" if row[key] is None else str(row[key]) for key, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


# {"metric": ..., "runs": {label: folder}, "comparisons": [{"rule": text, "rules": {label: [patience, min, cap]}}]}
MANIFEST = "runs.json"


def write_study(folder: str | Path) -> Path:
    """``folder/summary.md`` from ``folder/runs.json``: the runs it names, one table per stopping rule they are
    compared with; returns the path written."""
    folder = Path(folder)
    manifest = read_json(folder / MANIFEST)
    try:
        runs = {label: folder / sub for label, sub in manifest["runs"].items()}
        tables = [plateau_markdown(plateau_rows(runs, {k: tuple(v) for k, v in c["rules"].items()}),
                                   manifest["metric"], c["rule"]) for c in manifest["comparisons"]]
    except (KeyError, TypeError) as err:
        raise UserError(f"{folder / MANIFEST}: field {err}: expected metric, runs and comparisons[].rule/.rules "
                        f"with a rule for every run") from None
    out = folder / "summary.md"
    out.write_text("\n".join(tables), encoding="utf-8")
    return out


if __name__ == "__main__":       # python -m crt_core.experiments.plateau_study results/experiments/plateau
    print(f"wrote {write_study(sys.argv[1])}")

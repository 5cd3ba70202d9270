"""Where a table's numbers come from: the provenance footer of every paper table (docs/design.md §6).

:func:`collect_provenance` reads the run folders of one profile (``results/runs/<run-id>/config.json`` as written
by :func:`crt_core.training.train_run`, ``run.json`` and ``metrics.json``) and says:

- the data source (synthetic or PFN-PIC), its folder and the split counts from the split manifest;
- the backbone, its weights file, sha256 and whether they are pretrained or random;
- the SPICE status (:func:`crt_core.evaluation.metrics.spice_status` now, plus what the runs recorded);
- the seeds found, the profile, the git commit (``git rev-parse --short HEAD``; ``"unknown"`` outside a git
  checkout) and the date (UTC).

Where the runs disagree (two backbones in one profile), every value found is listed, never just the first.
"""
from __future__ import annotations

import datetime as _dt
import json
import subprocess
from pathlib import Path
from typing import Any

from crt_core.evaluation.metrics import spice_status
from crt_core.experiments.results import run_dirs

PROVENANCE_KEYS = ("data source", "data counts", "backbone", "weights", "SPICE", "selection metric", "seeds",
                   "profile", "runs", "commit", "date")
# the footer of a human study's table: what the study itself holds (crt_core.report.human.human_import)
STUDY_PROVENANCE_KEYS = ("study", "profile", "data", "runs", "items", "raters", "commit", "date")
# the footer of the main job's profile table: the job and where it ran (crt_core.jobs.job_profile)
JOB_PROVENANCE_KEYS = ("job", "profile", "machine", "commit", "measured by")


def git_commit(cwd: str | Path | None = None) -> str:
    """``git rev-parse --short HEAD`` of the checkout holding ``cwd`` (default: this package), else "unknown"."""
    where = Path(cwd) if cwd is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=where, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else "unknown"


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: line {err.lineno}: not valid JSON ({err.msg})") from None


def _distinct(values: list[Any]) -> list[Any]:
    seen: list[Any] = []
    for v in values:
        if v not in seen:
            seen.append(v)
    return seen


def _one_or_all(values: list[Any], missing: str = "missing") -> Any:
    values = _distinct([v for v in values if v is not None])
    if not values:
        return missing
    return values[0] if len(values) == 1 else values


def describe_counts(counts: Any) -> str:
    """``{"train": {"images": 11, ...}, ...}`` → "train 11 img / 252 obj / 728 instr; ..."."""
    if not isinstance(counts, dict):
        return "missing"
    parts = []
    for split in ("train", "valid", "test"):
        c = counts.get(split)
        if isinstance(c, dict):
            parts.append(f"{split} {c.get('images', '?')} img / {c.get('objects', '?')} obj / "
                         f"{c.get('instructions', '?')} instr")
    return "; ".join(parts) if parts else "missing"


def describe_weights(features: dict[str, Any]) -> str:
    """Weights file name, sha256 prefix and pretrained/random."""
    if not features:
        return "missing"
    if features.get("random"):
        return f"RANDOM weights (seed {features.get('random_seed')}), asked for explicitly"
    name = Path(str(features.get("weights", "?"))).name
    sha = str(features.get("weights_sha256") or "?")
    kind = "pretrained" if features.get("pretrained") else "not marked pretrained"
    source = features.get("weights_source")
    return f"{name} (sha256 {sha[:12]}…, {kind}{', ' + source if source else ''})"


def collect_provenance(profile_name: str, results_dir: str | Path = "results/runs") -> dict[str, Any]:
    """The provenance footer's fields (:data:`PROVENANCE_KEYS`) for the runs of ``profile_name``.

    Fields a run did not record are "missing"; with no runs at all, data/backbone fields are "missing (no runs)".
    """
    results_dir = Path(results_dir)
    dirs = run_dirs(results_dir, profile_name) if results_dir.is_dir() else []
    sources, roots, counts, backbones, weights, seeds, recorded_spice, selection = [], [], [], [], [], [], [], []
    for d in dirs:
        run = _read_json(d / "run.json")
        seeds.append(run.get("seed"))
        cfg_file = d / "config.json"
        if cfg_file.is_file():
            cfg = _read_json(cfg_file)
            prov = cfg.get("data_provenance") or {}
            data_cfg = (cfg.get("profile") or {}).get("data") or {}
            sources.append(data_cfg.get("source"))
            roots.append(data_cfg.get("data_root"))
            counts.append(describe_counts(prov.get("manifest_counts")))
            feats = prov.get("features") or {}
            backbones.append(feats.get("backbone"))
            weights.append(describe_weights(feats))
        metrics_file = d / "metrics.json"
        if metrics_file.is_file():
            metrics = _read_json(metrics_file)
            recorded_spice.append(metrics.get("spice_status"))
            selection.append(metrics.get("selection_metric"))
    none = "missing (no runs)" if not dirs else "missing"
    available, reason = spice_status()
    recorded = _one_or_all(recorded_spice, missing="not recorded")
    source = _one_or_all(sources, none)
    root = _one_or_all(roots, "")
    return {
        "data source": f"{source} ({root})" if isinstance(source, str) and isinstance(root, str) and root
        else source,
        "data counts": _one_or_all(counts, none),
        "backbone": _one_or_all(backbones, none),
        "weights": _one_or_all(weights, none),
        "SPICE": {"available now": available, "reason now": reason, "recorded by runs": recorded},
        "selection metric": _one_or_all(selection, none),
        "seeds": sorted({int(s) for s in seeds if s is not None}),
        "profile": profile_name,
        "runs": len(dirs),                  # finished runs
        "commit": git_commit(),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def spice_line(prov: dict[str, Any]) -> str:
    """One line for the SPICE status: available, or n/a with the reason."""
    spice = prov.get("SPICE", {})
    if spice.get("available now"):
        return str(spice.get("reason now"))
    recorded = spice.get("recorded by runs")
    reason = recorded if isinstance(recorded, str) and recorded != "not recorded" else spice.get("reason now")
    chosen = prov.get("selection metric")
    return f"n/a ({reason}); checkpoints were selected by {chosen}"


def describe_run(run_dir: Path) -> str:
    """"default_crt_g_s0 (crt, condition g, seed 0)" from the run folder's ``run.json`` ("run.json missing"
    when the folder is gone: a study keeps its runs' names even after they are deleted)."""
    run_file = run_dir / "run.json"
    if not run_file.is_file():
        return f"{run_dir.name} (run.json missing)"
    run = _read_json(run_file)
    return f"{run_dir.name} ({run.get('method', '?')}, condition {run.get('condition', '?')}, seed {run.get('seed', '?')})"


def study_provenance(study: dict[str, Any], runs: list[Path], raters: list[str], items: str) -> dict[str, Any]:
    """The footer fields (:data:`STUDY_PROVENANCE_KEYS`) of a human study's table, from the study itself: its id
    and kind, the runs its sentences came from, its items (``items``, e.g. "50 items × 3 sentences") and the
    raters whose sheets were imported."""
    return {"study": f"{study.get('id', '?')} ({study.get('kind', '?')}, sample seed {study.get('seed', '?')})",
            "profile": study.get("profile") or "unknown", "data": study.get("data_dir") or "unknown",
            "runs": [describe_run(r) for r in runs], "items": items,
            "raters": f"{len(raters)}: " + ", ".join(raters), "commit": git_commit(),
            "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}

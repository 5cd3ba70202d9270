"""How long the main job took, measured by the job itself, and the README's timing paragraph generated from it.

``make paper`` notes the time before its ``setup`` step and hands it to ``crt reproduce --job-started``. At the
end, :func:`write_job_timing` writes ``results/notebooks/timing.json``:

- each notebook's duration, read from the papermill metadata of its executed copy (``duration``,
  ``start_time``, ``end_time``);
- the setup (job start to the first notebook's start) and the model export after the last notebook;
- the machine: CPU model, logical cores, torch's CPU capability (AVX2, AVX512, ...), torch version;
- how many of the profile's runs were already finished before the job started (0: every run was trained here,
  as from a fresh clone), and the profile's two-runs-at-once / threads-per-run setting;
- the commit;
- with the stage records (``stage_dir``), where the time went per notebook, per run and per stage
  (:func:`crt_core.jobs.job_profile.job_stage_profile`), from which ``paper_tables/<profile>/profile.md`` is
  rendered (:func:`crt_core.jobs.job_profile.write_profile_table`).

:func:`timing_paragraph` renders it against the default job's time budget (:data:`BUDGET_SECONDS`), and
:func:`update_readme_timing` puts it between ``<!-- timing:begin -->`` and ``<!-- timing:end -->`` of the README,
so that no timing sentence there is typed by hand.
"""
from __future__ import annotations

import json
import math
import os
import platform
from datetime import datetime
from pathlib import Path
from typing import Any

import nbformat
import torch

from crt_core.config import get_profile
from crt_core.experiments.grid import is_finished
from crt_core.experiments.results import run_dirs
from crt_core.jobs.job_profile import job_stage_profile
from crt_core.paths import atomic_write_text, project_root
from crt_core.report.prose.readme_results import update_readme

BUDGET_SECONDS = 3600.0          # the default `make paper`'s time budget on 2 cores (docs/decisions.md)
TIMING_FILE = "timing.json"
BEGIN = "<!-- timing:begin -->"
END = "<!-- timing:end -->"
TRAIN_BEGIN = "<!-- train-time:begin -->"      # the "Your own image" section's sentence on one run's training
TRAIN_END = "<!-- train-time:end -->"
SHIPPED_RUN = "{profile}_crt_g_s0"              # the README's training sentence: the faithful CRT (g) that
#                                                 `crt train` trains by default (models/default/ is variant best's)


def notebook_durations(notebooks_dir: str | Path) -> dict[str, dict[str, Any]]:
    """{notebook name: {"seconds", "start", "end"}} from the papermill metadata of the executed copies in
    ``notebooks_dir``, in name order. ValueError naming the file and the field when a copy is not a readable
    notebook, has no finite papermill duration (it was not executed by papermill, or it failed) or an
    unreadable start or end time."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(Path(notebooks_dir).glob("[0-9][0-9]_*.ipynb")):
        try:
            meta = nbformat.read(path, as_version=4).metadata.get("papermill", {})
        except Exception as err:                       # nbformat's NotJSONError, a validation error, ...
            raise ValueError(f"{path}: not a readable notebook ({type(err).__name__}: {err})") from None
        seconds = meta.get("duration")
        if (isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds)
                or seconds < 0 or meta.get("exception")):
            raise ValueError(f"{path}: field 'metadata.papermill.duration' is {seconds!r} and the run "
                             f"exception={meta.get('exception')!r}: not a finished papermill execution")
        for field in ("start_time", "end_time"):
            try:
                _iso(meta.get(field))
            except (TypeError, ValueError):
                raise ValueError(f"{path}: field 'metadata.papermill.{field}' is {meta.get(field)!r}, not an "
                                 "ISO time") from None
        out[path.name] = {"seconds": round(float(seconds), 1), "start": meta.get("start_time"),
                          "end": meta.get("end_time")}
    return out


def machine_facts() -> dict[str, Any]:
    """CPU model (``/proc/cpuinfo``'s model name where there is one), logical cores, torch's CPU capability."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "logical_cores": os.cpu_count(), "torch": torch.__version__,
            "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
            "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}


def finished_runs(results_dir: str | Path, profile: str) -> int:
    """How many of ``profile``'s runs under ``results_dir`` the job would reuse now: finished in the grid's sense
    (:func:`crt_core.experiments.grid.is_finished`, metrics *and* checkpoint). A fresh clone holds the committed
    metrics without checkpoints and retrains every run, so it counts 0 there."""
    return sum(is_finished(run) for run in run_dirs(results_dir, profile))


SETUP_STAMP = ".venv/.setup-done"               # make setup touches it last; .venv/pyvenv.cfg is the venv's birth
SETUP_WORDS = {"built": "make setup built the venv from scratch",
               "reinstalled": "make setup reinstalled the lock into an existing venv",
               "found": "make setup found the venv built and up to date before the job, so this is not a fresh "
                        "clone's setup time"}


def setup_state(root: str | Path, job_started: float | None) -> str | None:
    """What ``make setup`` did in this job, from its files' times against ``job_started``: "built" (the venv's
    ``pyvenv.cfg`` is newer), "reinstalled" (only the stamp :data:`SETUP_STAMP` is newer: the lock or
    pyproject changed), "found" (both are older: nothing to do); None when the job start or the stamp is
    unknown."""
    stamp, created = Path(root) / SETUP_STAMP, Path(root) / ".venv" / "pyvenv.cfg"
    if job_started is None or not stamp.is_file():
        return None
    if created.is_file() and created.stat().st_mtime >= job_started:
        return "built"
    return "reinstalled" if stamp.stat().st_mtime >= job_started else "found"


def _iso(ts: str | None) -> datetime | None:
    return datetime.fromisoformat(ts) if ts else None


def job_timing(notebooks_dir: str | Path, profile: str, job_started: float | None, finished: float,
               runs_before: int | None, commit: str, measured_by: str = "the job itself", *,
               stage_dir: str | Path | None = None, results_dir: str | Path | None = None,
               export_stages: dict[str, Any] | None = None) -> dict[str, Any]:
    """The record that :func:`write_job_timing` saves. ``job_started`` / ``finished`` are Unix times (``job_started``
    None: not measured, so no setup and no total); ``runs_before`` the finished runs at the job's start;
    ``measured_by`` says who took the times (``crt reproduce`` itself, unless a record is assembled afterwards).
    With ``stage_dir`` (the notebooks' process records) and ``results_dir`` (the run folders), the record also
    holds the stage profile (:func:`crt_core.jobs.job_profile.job_stage_profile`; runs count when they finished
    after the job's start, or after the first notebook's start when the job's is unknown); ``export_stages``: the
    model export's stage record."""
    notebooks = notebook_durations(notebooks_dir)
    if not notebooks:
        raise ValueError(f"{notebooks_dir}: no executed notebooks (NN_*.ipynb) to time")
    train = get_profile(profile).train
    record: dict[str, Any] = {
        "profile": profile, "commit": commit, "measured_by": measured_by, "notebooks": notebooks,
        "notebooks_seconds": round(sum(n["seconds"] for n in notebooks.values()), 1),
        "setup_seconds": None, "export_seconds": None, "total_seconds": None,
        "runs_finished_before_start": runs_before, "parallel_runs": train.parallel_runs,
        "threads_per_run": train.threads, "machine": machine_facts(), "budget_seconds": BUDGET_SECONDS,
    }
    first, last = _iso(next(iter(notebooks.values()))["start"]), _iso(list(notebooks.values())[-1]["end"])
    if job_started is not None:
        record["total_seconds"] = round(finished - job_started, 1)
        if first is not None:
            record["setup_seconds"] = round(first.timestamp() - job_started, 1)
        record["setup_state"] = setup_state(project_root(), job_started)
    if last is not None:
        record["export_seconds"] = round(max(finished - last.timestamp(), 0.0), 1)
    if stage_dir is not None and results_dir is not None:
        since = job_started if job_started is not None else (first.timestamp() if first is not None else 0.0)
        record.update(job_stage_profile(notebooks, stage_dir, results_dir, profile, since, export_stages))
    return record


def write_job_timing(notebooks_dir: str | Path, record: dict[str, Any]) -> Path:
    """Save a :func:`job_timing` record as ``notebooks_dir/timing.json`` (atomically); returns the path."""
    path = Path(notebooks_dir) / TIMING_FILE
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return path


def timing_paragraph(record: dict[str, Any]) -> str:
    """The README's timing paragraph from a ``timing.json`` record."""
    nbs = ", ".join(f"{name[:2]} {n['seconds']:,.0f} s" for name, n in record["notebooks"].items())
    m = record["machine"]
    gpu = f", GPU {m['cuda']}" if m.get("cuda") else ""
    where = (f"commit {record['commit']}, {m['cpu']}, {m['logical_cores']} logical cores, torch {m['torch']} "
             f"(CPU capability {m['torch_cpu_capability']}){gpu}")
    threads = record.get("threads_per_run")
    per_run = "torch's default threads" if threads is None else f"{threads} thread" + ("s" if threads != 1 else "")
    runs = f"{record['parallel_runs']} runs trained at once, {per_run} each"
    before = record.get("runs_finished_before_start")
    reused = ("every run trained during the job" if before == 0 else
              "finished runs before the start: unknown" if before is None else
              f"{before} runs were already finished before the start and were reused, so this is not a "
              "fresh-clone time")
    total = record.get("total_seconds")
    if total is None:
        return (f"The notebooks of `make paper` took **{record['notebooks_seconds'] / 60:.1f} min** "
                f"({record['notebooks_seconds']:,.0f} s: {nbs}; {where}; {runs}; {reused}). Setup and the whole "
                f"job were not timed (`crt reproduce` ran without `--job-started`).")
    budget = record.get("budget_seconds", BUDGET_SECONDS)
    verdict = (f"That is within the {budget / 60:.0f}-minute budget." if total <= budget else
               f"That is **{(total - budget) / 60:.1f} min over** the {budget / 60:.0f}-minute budget.")
    state = SETUP_WORDS.get(record.get("setup_state"), "whether make setup built the venv or found it was not "
                            "recorded")
    parts = [f"setup {record['setup_seconds']:,.0f} s ({state})" if record.get("setup_seconds") is not None else None,
             f"notebooks {nbs}",
             f"model export {record['export_seconds']:,.0f} s" if record.get("export_seconds") is not None else None]
    return (f"`make paper` took **{total / 60:.1f} min** ({total:,.0f} s: "
            f"{'; '.join(p for p in parts if p)}), measured by {record.get('measured_by', 'the job itself')} "
            f"({where}; {runs}; {reused}). {verdict}")


def machine_text(record: dict[str, Any]) -> str:
    """The machine of a ``timing.json`` record in words ("AMD EPYC, 2 logical cores, CPU capability AVX2")."""
    m = record["machine"]
    gpu = f", GPU {m['cuda']}" if m.get("cuda") else ""
    return f"{m['cpu']}, {m['logical_cores']} logical cores, CPU capability {m['torch_cpu_capability']}{gpu}"


def training_sentence(summary: dict[str, Any], record: dict[str, Any], run_id: str) -> str:
    """How long one committed run's training took, from its ``summary.json`` and the job's machine (``record``):
    the README's "Your own image" sentence, never typed."""
    threads = record.get("threads_per_run")
    per_run = "torch's default threads" if threads is None else f"{threads} thread" + ("s" if threads != 1 else "")
    return (f"The committed `{run_id}` trained for {summary['steps']:,} steps in {summary['seconds_this_process']:,.0f} s "
            f"({summary['seconds_per_step_this_process']:.3f} s a step; {per_run}, {record['parallel_runs']} runs at "
            f"once) on the job's machine ({machine_text(record)}); building the feature cache the first time comes "
            f"on top.")


def update_readme_timing(readme: str | Path, record: dict[str, Any], results_dir: str | Path | None = None) -> bool:
    """Rewrite the README's timing block from ``record`` and, given ``results_dir`` holding the faithful CRT (g)
    seed-0 run (:data:`SHIPPED_RUN`) with a ``summary.json``, its training sentence (:func:`training_sentence`); True
    when the file changed."""
    changed = update_readme(readme, timing_paragraph(record), begin=BEGIN, end=END)
    run_id = SHIPPED_RUN.format(profile=record["profile"])
    summary = Path(results_dir) / run_id / "summary.json" if results_dir is not None else None
    if summary is not None and summary.is_file():
        sentence = training_sentence(json.loads(summary.read_text(encoding="utf-8")), record, run_id)
        changed = update_readme(readme, sentence, begin=TRAIN_BEGIN, end=TRAIN_END) or changed
    return changed

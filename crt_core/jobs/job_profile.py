"""Where the main job's minutes go: its stage records added up per notebook, per run and per stage, and the
table ``paper_tables/<profile>/profile.md`` rendered from them, so that a regression shows.

What is added up (the records are :mod:`crt_core.stage_timing`'s; seconds are wall-clock, a nested stage counts
only in the inner one):

- **per notebook**: the process records that the notebook's kernel and its worker processes wrote into
  ``STAGE_DIR/<notebook stem>/process-*.json`` (``crt reproduce`` points ``$CRT_STAGE_TIMING_DIR`` there);
- **per run**: ``RUN/stage_timing.json`` of every run of the profile that finished during this job (its
  ``finished_unix`` at or after the job's start); a run that finished during the job without one is an error;
- **per stage**: the sums over all those processes and the model export, beside the part inside runs.

Processes overlap when runs train at once (``parallel_runs`` > 1), so process-seconds add up to more than the
job's wall time; the table says so, and shows the time that no stage covers ("not in any stage") as a line of its
own, never spread over the stages. A record that is not well formed raises ValueError naming the file and the
field: a profile with a silently missing part would mislead.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

from crt_core.experiments.results import run_dirs
from crt_core.paths import atomic_write_text, read_json
from crt_core.report.tables.table_format import Cell, Table, to_markdown
from crt_core.stage_timing import RUN_STAGE_FILE, check_stage_record

PROFILE_TABLE = "profile.md"
NOT_IN_ANY_STAGE = "not in any stage"


# ------------------------------------------------------------------------------------------------ reading records

def read_stage_file(path: Path, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """A stage record file, checked (:func:`crt_core.stage_timing.check_stage_record`); ValueError naming the file
    and the field when it is unreadable or malformed."""
    return check_stage_record(read_json(path), str(path), extra)


def add_records(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Sum of stage records → ``{"processes", "process_seconds", "stages", "calls", "not_in_any_stage"}``
    (stages sorted by name; seconds rounded to 1 ms)."""
    stages: dict[str, float] = {}
    calls: dict[str, int] = {}
    total, n = 0.0, 0
    for record in records:
        n += 1
        total += float(record["seconds"])
        for name, seconds in record["stages"].items():
            stages[name] = stages.get(name, 0.0) + float(seconds)
            calls[name] = calls.get(name, 0) + int(record["calls"].get(name, 0))
    stages = {k: round(v, 3) for k, v in sorted(stages.items())}
    return {"processes": n, "process_seconds": round(total, 3), "stages": stages,
            "calls": {k: calls[k] for k in stages}, "not_in_any_stage": round(total - sum(stages.values()), 3)}


def notebook_stage_records(stage_dir: str | Path, notebooks: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Notebook name → :func:`add_records` of the process records under ``stage_dir/<notebook stem>/`` (0
    processes when the notebook's kernel timed nothing and wrote none)."""
    out = {}
    for name in notebooks:
        folder = Path(stage_dir) / Path(name).stem
        files = sorted(folder.glob("process-*.json")) if folder.is_dir() else []
        out[name] = add_records(read_stage_file(f) for f in files)
    return out


def runs_finished_since(results_dir: str | Path, profile: str, since_unix: float) -> dict[str, dict[str, Any]]:
    """Run id → its ``stage_timing.json`` for every finished run of ``profile`` under ``results_dir`` that
    finished at or after ``since_unix``. A run whose ``metrics.json`` was written since then but which has no
    stage record is a ValueError naming the file (never skipped)."""
    out = {}
    for run_dir in run_dirs(results_dir, profile):
        path = run_dir / RUN_STAGE_FILE
        if not path.is_file():
            if (run_dir / "metrics.json").stat().st_mtime >= since_unix:
                raise ValueError(f"{path}: missing, but {run_dir.name} finished during this job (its metrics.json "
                                 f"is newer than the job's start); every run of crt_core.experiments.grid writes one")
            continue
        record = read_stage_file(path, extra=("run_id", "finished_unix"))
        finished = record["finished_unix"]
        if isinstance(finished, bool) or not isinstance(finished, (int, float)):
            raise ValueError(f"{path}: field 'finished_unix' is {finished!r}, not a Unix time")
        if finished >= since_unix:
            out[str(record["run_id"])] = record
    return out


def _notebook_of(finished_unix: float, notebooks: Mapping[str, Mapping[str, Any]]) -> str | None:
    for name, nb in notebooks.items():
        start, end = nb.get("start"), nb.get("end")
        if start and end and datetime.fromisoformat(start).timestamp() <= finished_unix \
                <= datetime.fromisoformat(end).timestamp():
            return name
    return None


def job_stage_profile(notebooks: Mapping[str, Mapping[str, Any]], stage_dir: str | Path,
                      results_dir: str | Path, profile: str, since_unix: float,
                      export_stages: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The stage fields of the main job's ``timing.json`` (:func:`crt_core.jobs.job_timing.job_timing`):
    ``{"notebook_stages": {notebook: add_records(...)}, "runs": {run id: {"notebook", "seconds", "stages",
    "calls", "not_in_any_stage"}}, "export_stages", "stages": add_records(all processes and the export),
    "run_stages": add_records(the runs)}``."""
    per_notebook = notebook_stage_records(stage_dir, notebooks)
    runs = {run_id: {"notebook": _notebook_of(r["finished_unix"], notebooks),
                     **{k: r[k] for k in ("seconds", "stages", "calls")},
                     "not_in_any_stage": round(r["seconds"] - sum(r["stages"].values()), 3)}
            for run_id, r in sorted(runs_finished_since(results_dir, profile, since_unix).items())}
    export = dict(export_stages) if export_stages else None
    if export is not None:
        check_stage_record(export, "the model export's stage record")

    def as_records(summed: Mapping[str, Any]) -> dict[str, Any]:    # add_records output → a record to add again
        return {"seconds": summed["process_seconds"], "stages": summed["stages"], "calls": summed["calls"]}

    everything = [as_records(s) for s in per_notebook.values()] + ([export] if export else [])
    return {"notebook_stages": per_notebook, "runs": runs, "export_stages": export,
            "stages": add_records(everything), "run_stages": add_records(runs.values())}


# ------------------------------------------------------------------------------------------------------- the table

def _s(seconds: float | None) -> str:
    return "—" if seconds is None else f"{seconds:,.1f}"


def _share(part: float, whole: float) -> str:
    return f"{100.0 * part / whole:.1f}%" if whole > 0 else "—"


def _require(record: Mapping[str, Any], field: str) -> Any:
    if field not in record:
        raise ValueError(f"timing record: field {field!r} is missing (was it written by crt reproduce with the stage "
                         "profile, crt_core.jobs.job_profile?)")
    return record[field]


def stage_table(record: Mapping[str, Any]) -> Table:
    """Per stage, over every process of the job: seconds, share, calls, the part inside runs and outside them;
    sorted by seconds; then the time in no stage and the total."""
    total, runs = _require(record, "stages"), _require(record, "run_stages")
    whole = total["process_seconds"]
    names = sorted(total["stages"], key=lambda k: (-total["stages"][k], k))
    rows = []
    for name in names:
        seconds, in_runs = total["stages"][name], runs["stages"].get(name, 0.0)
        rows.append([Cell(name), Cell(_s(seconds)), Cell(_share(seconds, whole)), Cell(str(total["calls"][name])),
                     Cell(_s(in_runs)), Cell(_s(seconds - in_runs))])
    rest, rest_runs = total["not_in_any_stage"], runs["not_in_any_stage"]
    rows.append([Cell(NOT_IN_ANY_STAGE), Cell(_s(rest)), Cell(_share(rest, whole)), Cell("—"), Cell(_s(rest_runs)),
                 Cell(_s(rest - rest_runs))])
    rows.append([Cell("all processes", bold=True), Cell(_s(whole), bold=True), Cell(_share(whole, whole)),
                 Cell("—"), Cell(_s(runs["process_seconds"])), Cell(_s(whole - runs["process_seconds"]))])
    notes = [f"Wall-clock seconds inside each stage, summed over the job's {total['processes']} timed processes "
             "(each notebook's kernel, the grid's worker processes, the model export); a stage nested in another "
             "counts only in the inner one (crt_core.stage_timing).",
             "When runs train at once the processes overlap, so process-seconds add up to more than the job's wall "
             "time; 'waiting for worker processes' is a kernel idle while its workers train, beside their stages.",
             f"'{NOT_IN_ANY_STAGE}' is process time no named stage covers (imports, data splits, the notebooks' own "
             "cells, ...): total minus the sum of the stages, shown and never spread over them.",
             f"'in runs': from the stage_timing.json of the {len(record.get('runs', {}))} runs that finished during "
             "this job; 'outside runs': the rest (feature cache, listeners, tables, ...)."]
    return Table("profile_stages", "Where the time goes, per stage", ["stage", "seconds", "share", "calls",
                 "in runs, s", "outside runs, s"], rows, notes)


def notebook_table(record: Mapping[str, Any]) -> Table:
    """Per notebook (with the setup and the model export): wall seconds, the processes timed, their
    process-seconds, the part in stages, the part in no stage, and the largest stage."""
    per = _require(record, "notebook_stages")
    rows = []
    if record.get("setup_seconds") is not None:
        rows.append([Cell("setup"), Cell(_s(record["setup_seconds"]))] + [Cell("—")] * 5)
    for name, nb in record["notebooks"].items():
        p = per.get(name) or {"processes": 0, "process_seconds": 0.0, "stages": {}, "not_in_any_stage": 0.0}
        largest = max(p["stages"], key=lambda k: p["stages"][k], default=None)
        rows.append([Cell(name), Cell(_s(nb["seconds"])), Cell(str(p["processes"])), Cell(_s(p["process_seconds"])),
                     Cell(_s(sum(p["stages"].values()))), Cell(_s(p["not_in_any_stage"])),
                     Cell("—" if largest is None else f"{largest} ({_s(p['stages'][largest])} s)")])
    export = record.get("export_stages")
    if record.get("export_seconds") is not None:
        rows.append([Cell("model export"), Cell(_s(record["export_seconds"])), Cell("1" if export else "—"),
                     Cell(_s(export["seconds"]) if export else "—"),
                     Cell(_s(sum(export["stages"].values())) if export else "—"),
                     Cell(_s(export["seconds"] - sum(export["stages"].values())) if export else "—"), Cell("—")])
    total = record.get("total_seconds")
    rows.append([Cell("whole job", bold=True), Cell(_s(total if total is not None else record["notebooks_seconds"]),
                                                    bold=True)] + [Cell("—")] * 5)
    notes = ["wall s: the notebook's papermill duration (setup: job start to the first notebook; the whole job "
             "without --job-started: the notebooks only). The process columns are the notebook's kernel and its "
             "worker processes together."]
    return Table("profile_notebooks", "Per notebook", ["step", "wall s", "processes", "process-seconds",
                                                       "in stages, s", f"{NOT_IN_ANY_STAGE}, s", "largest stage"],
                 rows, notes)


def run_table(record: Mapping[str, Any]) -> Table:
    """Per run that finished during the job, longest first: its notebook, its seconds, each stage (the columns
    sorted by their sum over the runs) and the time in no stage; then the sum over the runs."""
    runs, summed = _require(record, "runs"), _require(record, "run_stages")
    names = sorted(summed["stages"], key=lambda k: (-summed["stages"][k], k))
    rows = []
    for run_id, r in sorted(runs.items(), key=lambda kv: (-kv[1]["seconds"], kv[0])):
        rows.append([Cell(run_id), Cell((r.get("notebook") or "—")[:2]), Cell(_s(r["seconds"]))]
                    + [Cell(_s(r["stages"].get(n))) if n in r["stages"] else Cell("—") for n in names]
                    + [Cell(_s(r["not_in_any_stage"]))])
    rows.append([Cell(f"all {len(runs)} runs", bold=True), Cell("—"), Cell(_s(summed["process_seconds"]), bold=True)]
                + [Cell(_s(summed["stages"][n])) for n in names] + [Cell(_s(summed["not_in_any_stage"]))])
    notes = ["Each run's own process-seconds from its RUN/stage_timing.json (training, then the test split's "
             "beam search and scoring); runs trained at once overlap in wall time."]
    return Table("profile_runs", "Per run", ["run", "notebook", "seconds", *names, NOT_IN_ANY_STAGE], rows, notes)


def profile_markdown(record: Mapping[str, Any]) -> str:
    """``profile.md`` from a ``timing.json`` record: a heading, the machine, the commit and the totals, then the
    stage, notebook and run tables (one provenance footer at the end)."""
    m = record["machine"]
    total = record.get("total_seconds")
    threads = record.get("threads_per_run")
    gpu = f", GPU {m['cuda']}" if m.get("cuda") else ""
    machine = (f"{m['cpu']}, {m['logical_cores']} logical cores, torch {m['torch']} (CPU capability "
               f"{m['torch_cpu_capability']}){gpu}")
    stages = _require(record, "stages")
    wall = (f"the whole job took **{total:,.0f} s ({total / 60:.1f} min)** of wall time" if total is not None else
            f"the notebooks took **{record['notebooks_seconds']:,.0f} s** of wall time (the whole job was not "
            "timed: no --job-started)")
    intro = (f"Profile `{record['profile']}`, commit {record['commit']}, on {machine}; "
             f"{record.get('parallel_runs')} runs trained at once, "
             f"{'torch default' if threads is None else threads} thread(s) each. {wall[0].upper()}{wall[1:]}; its "
             f"{stages['processes']} timed processes spent {stages['process_seconds']:,.0f} process-seconds, "
             f"{stages['not_in_any_stage']:,.0f} of them in no named stage.")
    prov = {"job": "crt reproduce (the main job)", "profile": record["profile"], "machine": machine,
            "commit": record["commit"], "measured by": record.get("measured_by", "the job itself")}
    tables = [stage_table(record), notebook_table(record), run_table(record)]
    tables[-1].provenance = prov
    body = "\n".join(to_markdown(t, footer=(t is tables[-1])) for t in tables)
    return (f"# Where the main job's time goes (`{record['profile']}`)\n\n{intro}\n\n"
            f"Generated by crt_core.jobs.job_profile from the job's timing.json; do not edit.\n\n{body}")


def write_profile_table(record: Mapping[str, Any], tables_dir: str | Path) -> Path:
    """Write :func:`profile_markdown` to ``tables_dir/<profile>/profile.md`` (atomically); returns the path."""
    path = Path(tables_dir) / str(record["profile"]) / PROFILE_TABLE
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, profile_markdown(record))
    return path

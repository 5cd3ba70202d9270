"""The main job: execute the ordered notebooks headless with papermill, injecting the profile.

Executed copies go to ``results/notebooks/``. A failing cell stops the run with exit code 1, keeps the partial
notebook and names the failing cell.

Progress: after each notebook, one line on stderr says how many of how many are done, which one runs next, the
time elapsed and about how long is left (:class:`crt_core.experiments.progress.LoopProgress`), the estimate
weighted by each notebook's time in the previous job's ``timing.json`` when there is one for the profile. The
line is printed by this process, never by the kernels: papermill runs them with ``log_output=False`` and
``progress_bar=False``, so nothing of it lands in an executed notebook.

Profile: each notebook's kernel (and every process it starts) writes its stage record
(:mod:`crt_core.stage_timing`) into a folder of its own under a temporary directory, named by
``$CRT_STAGE_TIMING_DIR``; the whole job adds them up with the runs' records into ``timing.json`` and renders
``paper_tables/<profile>/profile.md`` (:mod:`crt_core.jobs.job_profile`; beside ``timing.json`` when the
notebooks go elsewhere than the project's ``results/notebooks``).

No orphans: SIGTERM unwinds the job as an interrupt, then ends it as SIGTERM does, after one line
(:func:`~crt_core.evaluation.lifetime.sigterm_raises`), and the job is the owner (``$CRT_JOB_PID``) of every
process its kernels start. A kernel ends within a second of this process (ipykernel's parent poller), its grid
workers with it, their Java and the shared METEOR server with the owner (:mod:`crt_core.evaluation.lifetime`).
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path

import nbformat
import papermill as pm

from crt_core.errors import UserError
from crt_core.evaluation.lifetime import job_owner, sigterm_raises
from crt_core.experiments.export import export_default_model
from crt_core.experiments.progress import LoopProgress
from crt_core.folders import claim_folder
from crt_core import stage_timing
from crt_core.jobs import job_profile, job_timing
from crt_core.paths import display_path, project_root, resolve
from crt_core.report.prose.notebook_time import HOW_LONG, measured_time
from crt_core.report.tables.provenance import git_commit


def notebook_paths(root: Path | None = None) -> list[Path]:
    """notebooks/NN_*.ipynb in order."""
    folder = (root or project_root()) / "notebooks"
    return sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb"))


def _failing_cell(path: Path) -> str:
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error":
                first = cell.source.strip().splitlines()[:1]
                return (f"cell {i} ({first[0][:60] if first else 'empty'}): "
                        f"{out.get('ename')}: {out.get('evalue')}")
    return "unknown cell"


@contextmanager
def _kernel_environment(name: str, value: str):
    """``$name=value`` while a notebook runs (its kernel inherits it), then as before."""
    previous = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = previous


def _headless_kernels():
    """``CRT_HEADLESS=1`` while a notebook runs; its kernel inherits it, so no interactive widget (and no widget
    state) ends up in an executed copy that gets committed (:mod:`crt_core.report.figures.explorer`)."""
    return _kernel_environment("CRT_HEADLESS", "1")


SOURCE_NOTE = "> This is the source, kept without outputs."   # how each source's first cell begins its note


def executed_copy_note(source: Path, target: Path, profile: str, commit: str) -> str:
    """The first cell's note of an executed copy: what it is and a link to its source that works from where the
    copy lies (relative to ``target``'s folder)."""
    link = Path(os.path.relpath(source, target.parent)).as_posix()
    return (f"> This is an executed copy, written by the main job (`crt reproduce`, profile {profile}, commit "
            f"{commit}). Its source, kept without outputs, is [`{display_path(source)}`]({link}).")


def mark_executed_copy(target: Path, source: Path, profile: str, commit: str) -> None:
    """Rewrite an executed copy for committing: its first cell says it is an executed copy and links its source
    (the source's own note, :data:`SOURCE_NOTE`, links the copy instead), and papermill's recorded input and
    output paths are repo-relative (no machine's absolute path in a committed notebook). ValueError naming the
    file when the first cell has no source note to replace."""
    nb = nbformat.read(target, as_version=4)
    meta = nb.metadata.get("papermill", {})
    for key in ("input_path", "output_path"):
        if meta.get(key):
            meta[key] = display_path(meta[key])
    first = nb.cells[0] if nb.cells else None
    lines = first.source.splitlines() if first is not None else []
    hits = [i for i, line in enumerate(lines) if line.startswith(SOURCE_NOTE)]
    if first is None or first.cell_type != "markdown" or len(hits) != 1:
        raise ValueError(f"{target}: cell 0 must be a markdown cell with one line starting {SOURCE_NOTE!r} (the "
                         f"source {display_path(source)} lacks it)")
    lines[hits[0]] = executed_copy_note(source, target, profile, commit)
    first.source = "\n".join(lines)
    nbformat.write(nb, target)


def restate_measured_times(out: Path, record: Path) -> list[str]:
    """Re-render the "How long" line of every executed copy in ``out`` from ``record``, the timing this job has
    just written: while a notebook ran it could only read the previous job's record, which the new one replaces,
    so without this its line would name a commit and a time that no committed file holds any more. Only the
    stream outputs that begin with "How long:" of cells calling ``measured_time`` change; the papermill
    metadata (the durations the record was read from) stays as it was. Returns the names of the copies changed."""
    changed = []
    for path in sorted(out.glob("[0-9][0-9]_*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        touched = False
        for cell in nb.cells:
            if cell.cell_type != "code" or "measured_time(" not in cell.source:
                continue
            for output in cell.get("outputs", []):
                if output.get("output_type") == "stream" and str(output.get("text", "")).startswith(HOW_LONG):
                    output["text"] = measured_time(path.name, record) + "\n"
                    touched = True
        if touched:
            nbformat.write(nb, path)
            changed.append(path.name)
    return changed


def execute_notebook(nb: Path, target: Path, profile: str, kernel: str, stage_dir: Path | None = None) -> None:
    """Run one notebook headless into ``target`` with the profile injected (papermill; the kernel's output is
    kept in the notebook, not echoed here). With ``stage_dir``, the kernel and its processes write their stage
    records there (``$CRT_STAGE_TIMING_DIR``). Raises ``papermill.PapermillExecutionError`` on a failing cell."""
    records = _kernel_environment(stage_timing.RECORD_DIR_ENV, str(stage_dir)) if stage_dir else nullcontext()
    with _headless_kernels(), records:
        pm.execute_notebook(str(nb), str(target), parameters={"profile": profile}, kernel_name=kernel,
                            cwd=str(nb.parent), progress_bar=False, log_output=False)


def expected_seconds(out_dir: Path, profile: str) -> dict[str, float]:
    """Notebook name → seconds it took in the previous job of ``profile`` (``out_dir/timing.json``); empty when
    there is no readable record of that profile (the estimate then counts every notebook alike)."""
    try:
        record = json.loads((out_dir / job_timing.TIMING_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not (isinstance(record, dict) and record.get("profile") == profile
            and isinstance(record.get("notebooks"), dict)):
        return {}
    return {name: float(n["seconds"]) for name, n in record["notebooks"].items()
            if isinstance(n, dict) and isinstance(n.get("seconds"), (int, float))}


def notebook_out_dir(profile: str) -> str:
    """Where a profile's executed copies go by default: ``results/notebooks`` for the default profile (the committed
    ones), ``results/notebooks/<profile>`` for any other, so that a dry run (``make paper PROFILE=smoke``) never
    writes over the main job's committed notebooks and timing record."""
    return "results/notebooks" if profile == "default" else f"results/notebooks/{profile}"


def run_notebooks(profile: str = "default", only: list[str] | None = None,
                  out_dir: str | None = None, kernel: str = "python3", job_started: float | None = None) -> int:
    """Run the notebooks in order. The whole job (no ``only``) then exports the default model and writes
    ``out_dir/timing.json`` (:mod:`crt_core.jobs.job_timing`; ``job_started`` is the Unix time before setup, as
    ``make paper`` passes it) and its profile table (:mod:`crt_core.jobs.job_profile`); for the default profile
    into the project's ``results/notebooks`` it also rewrites the README's timing paragraph."""

    notebooks = notebook_paths()
    if only:
        chosen = [p for p in notebooks if any(o in p.name for o in only)]
        if notebooks and not chosen:
            raise UserError(f"--only {' '.join(only)}: no notebook name contains it; the notebooks are "
                            f"{', '.join(p.name for p in notebooks)}")
        notebooks = chosen
    if not notebooks:
        print("crt reproduce: no notebooks found under notebooks/", file=sys.stderr)
        return 2
    out = resolve(out_dir if out_dir is not None else notebook_out_dir(profile))
    claim_folder(out, "executed notebooks", "--out",       # ours or new (crt_core.folders), before any notebook runs
                 legacy=lambda f: (f / job_timing.TIMING_FILE).is_file() or any(f.glob("*.ipynb")))
    runs_before = job_timing.finished_runs(resolve("results/runs"), profile)
    with sigterm_raises("crt reproduce: terminated (SIGTERM); its kernels end with it"), job_owner(), \
            tempfile.TemporaryDirectory(prefix="crt-stages-") as stage_root:
        rc = _execute_in_order(notebooks, out, profile, kernel, Path(stage_root))
        if rc or only:
            return rc
        # the whole job: ship its model, variant best seed 0 (crt_core.experiments.export.shipped_run)
        before, t0 = stage_timing.snapshot(), time.perf_counter()
        export_default_model(profile)
        export_stages = stage_timing.stages_since(before, time.perf_counter() - t0, pid=os.getpid())
        record = job_timing.job_timing(out, profile, job_started, time.time(), runs_before, git_commit(),
                                       stage_dir=stage_root, results_dir=resolve("results/runs"),
                                       export_stages=export_stages)
    timing_path = job_timing.write_job_timing(out, record)
    print(f"timing: {timing_path}")
    restated = restate_measured_times(out, Path(timing_path))
    print(f"'How long' lines restated from this job's record in {len(restated)} executed copies")
    project_job = out.resolve() == (project_root() / "results" / "notebooks").resolve()
    print(f"profile: {job_profile.write_profile_table(record, project_root() / 'paper_tables' if project_job else out)}")
    if profile == "default" and project_job:
        job_timing.update_readme_timing(project_root() / "README.md", record, results_dir=resolve("results/runs"))
    return 0


def _execute_in_order(notebooks: list[Path], out: Path, profile: str, kernel: str, stage_root: Path) -> int:
    """Execute ``notebooks`` into ``out``, each kernel's stage records into ``stage_root/<notebook stem>``, with a
    progress line after each; 1 at the first failing one (its partial copy kept), else 0."""
    t_all = time.perf_counter()
    names = [nb.name for nb in notebooks]
    eta = LoopProgress("crt reproduce", names, expected_seconds(out, profile), seconds=True)
    eta.begin(running=names[:1])
    for k, nb in enumerate(notebooks, 1):
        target = out / nb.name
        print(f"[{k}/{len(notebooks)}] {nb.name} (profile={profile}) ...", flush=True)
        t0 = time.perf_counter()
        (stage_root / nb.stem).mkdir(parents=True, exist_ok=True)
        try:
            execute_notebook(nb, target, profile, kernel, stage_dir=stage_root / nb.stem)
        except pm.PapermillExecutionError as err:
            print(f"[{k}/{len(notebooks)}] {nb.name} FAILED in {_failing_cell(target)}\n"
                  f"  partial notebook kept at {target}\n  {err.ename}: {err.evalue}", file=sys.stderr)
            return 1
        mark_executed_copy(target, nb, profile, git_commit())
        print(f"[{k}/{len(notebooks)}] {nb.name} done in {time.perf_counter() - t0:.1f} s -> {target}", flush=True)
        eta.finished(nb.name, running=names[k:k + 1])
    print(f"all {len(notebooks)} notebooks done in {time.perf_counter() - t_all:.1f} s")
    return 0

"""Times a notebook states, measured, never estimated.

:func:`measured_time` is the "How long" line of each notebook: the notebook's own duration in the main job that
wrote ``results/notebooks/timing.json`` (:mod:`crt_core.jobs.job_timing`), with that job's profile, commit and
machine. :func:`speedup_words` compares two timed calls in words that stay true when their ratio is near 1.
"""
from __future__ import annotations

import math
from typing import Any

from crt_core.experiments.progress import format_duration
from crt_core.paths import display_path, read_json, resolve

HOW_LONG = "How long:"                          # how every line of measured_time begins
TIMING_RECORD = "results/notebooks/timing.json"   # the main job's measured times (crt_core.jobs.job_timing)


def speedup_words(first_s: float, second_s: float) -> str:
    """How the second of two timed calls compares with the first, in words that stay true near a ratio of 1:
    "3.4× faster", "12× faster", "about as fast (ratio 1.05)", "slower (ratio 0.80)"."""
    if not (math.isfinite(first_s) and math.isfinite(second_s)) or first_s <= 0 or second_s <= 0:
        return "not comparable (a call took no measurable time)"
    ratio = first_s / second_s
    if ratio >= 10:
        return f"{ratio:.0f}× faster"
    if ratio >= 1.2:
        return f"{ratio:.1f}× faster"
    if ratio > 1 / 1.2:
        return f"about as fast (ratio {ratio:.2f})"
    return f"slower (ratio {ratio:.2f})"


def measured_time(notebook: str, record: str | Any = TIMING_RECORD) -> str:
    """How long ``notebook`` (e.g. "01_data_split.ipynb") took in the main job that wrote ``record``
    (``results/notebooks/timing.json``, :mod:`crt_core.jobs.job_timing`), with that job's profile, commit and
    machine: the only time a notebook states, since it is measured. Says so when there is no record or the record
    has no such notebook; ValueError naming the file and field when the record is malformed."""
    path = resolve(record)
    shown = display_path(path)
    if not path.is_file():
        return f"{HOW_LONG} no measured time ({shown} does not exist; the main job `crt reproduce` writes it)."
    rec = read_json(path)
    entry = (rec.get("notebooks") or {}).get(notebook) if isinstance(rec, dict) else None
    if entry is None:
        return f"{HOW_LONG} no measured time ({shown} has no entry for {notebook})."
    seconds = entry.get("seconds") if isinstance(entry, dict) else None
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        raise ValueError(f"{shown}: field 'notebooks.{notebook}.seconds' is {seconds!r}, not a number of seconds")
    machine = rec.get("machine") or {}
    cores = machine.get("logical_cores")
    gpu = f", GPU {machine['cuda']}" if machine.get("cuda") else ""
    before = rec.get("runs_finished_before_start")
    reused = ("" if not before else f"; {before} runs were already finished before that job started, so it is not a "
              "fresh-clone time")
    took = format_duration(float(seconds)) + (f" ({float(seconds):,.0f} s)" if seconds >= 60 else "")
    return (f"{HOW_LONG} {took} in the main job recorded in "
            f"{shown} (profile {rec.get('profile', '?')}, commit {rec.get('commit', '?')}, "
            f"{machine.get('cpu', '?')}, {cores if cores is not None else '?'} logical cores{gpu}{reused}). Another "
            "profile or machine takes a different time.")

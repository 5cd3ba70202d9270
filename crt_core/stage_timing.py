"""Wall seconds per named stage of the work, accumulated in one record per process: where a job's minutes go.

    from crt_core.stage_timing import stage

    with stage("beam search"):
        tokens = beam_search(model, feats, ...)

    @stage("bootstrap")
    def paired_image_bootstrap(...): ...

What is measured: wall-clock seconds (``time.perf_counter``) from entering a stage to leaving it, **exclusive of
the named stages opened inside it**. A nested stage is counted once, in the inner stage; the outer one gets only
the time outside its inner stages (validation's greedy decoding stays in "validation", its CIDEr-D goes to
"scoring"). So the stages of one thread never sum to more than that thread's wall time, and a stage that calls
itself (a scorer calling a scorer) is not counted twice. ``calls`` counts the entries of each stage.

Cost: two clock reads, a lock and a few dict updates per stage (about 2 µs on the 2-core machine), whether or
not anything reads the record. Threads: each has its own stack of open stages; the totals are shared under a lock.

Processes: the record belongs to one process; a forked child starts from an empty record, not its parent's
totals. Two places read it:

- a grid run (:func:`crt_core.experiments.grid.run_one`) takes a :func:`snapshot` when it starts and writes
  :func:`stages_since` into ``RUN/stage_timing.json`` (:data:`RUN_STAGE_FILE`) when it ends; it runs in one
  process, alone there, so the difference is that run's own stages;
- with ``$CRT_STAGE_TIMING_DIR`` set (the main job sets it for each notebook, :mod:`crt_core.jobs.reproduce`;
  the notebook's kernel and its grid workers inherit it), every process writes its whole record,
  :func:`process_record`, to ``DIR/process-<pid>-<start>.json``: when an outermost stage ends (at most every
  :data:`FLUSH_SECONDS`) and at exit (``atexit``; multiprocessing's finalizers for forked workers, which leave
  through ``os._exit``). :mod:`crt_core.jobs.job_profile` adds them up. ``DIR`` must exist (the job makes it); a
  record that cannot be written is a warning, once, never an error in the work being timed.

The stage names the package uses are the constants below; the profile table shows whatever names it finds.
"""
from __future__ import annotations

import atexit
import json
import multiprocessing
import multiprocessing.util
import os
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from contextlib import ContextDecorator
from pathlib import Path
from typing import Any

# The stages the package times (each at the call site named in its comment).
FEATURE_EXTRACTION = "feature extraction"     # features.cache.build_feature_store: the backbone over every crop
FEATURE_CACHE = "feature cache"               # features.cache.load_or_build_features: hashing, loading, saving
TRAINING_STEPS = "training steps"             # training.loop: each optimiser step (batch, forward, backward, Adam)
SCST_STEPS = "SCST steps"                     # training.scst.scst_train: each step (samples, rewards, backward, Adam)
VALIDATION = "validation"                     # training.loop: periodic greedy decoding of the valid split
CHECKPOINTS = "checkpoints"                   # training.checkpoint.save_checkpoint: last.pt, best.pt
BEAM_SEARCH = "beam search"                   # decoding.search.beam_search
SAMPLING = "sampling"                         # decoding.search.sample_decode and rerank.speaker_logprob (its scores)
SCORING = "scoring"                           # evaluation.metrics: BLEU, ROUGE-L, CIDEr-D in Python, input checks
JAVA = "METEOR/Java"                          # evaluation.java / spice: PTB tokenizer, METEOR start + calls, SPICE
LISTENER = "listener"                         # training.listener: training and scoring the listeners
BOOTSTRAP = "bootstrap"                       # evaluation.bootstrap: the resampled intervals
RUN_DIAGNOSTICS = "run diagnostics"             # experiments.run_diagnostics: samples, encoder probe, direction pairs
WAITING_FOR_WORKERS = "waiting for worker processes"   # experiments.parallel_runs: the caller while workers train

RECORD_DIR_ENV = "CRT_STAGE_TIMING_DIR"
RUN_STAGE_FILE = "stage_timing.json"
FLUSH_SECONDS = 5.0          # at most one record file write per this many seconds (plus one at exit)


class _Frame:
    """One open stage on a thread's stack: its name, when it opened, and the seconds of named stages inside it."""

    __slots__ = ("name", "opened", "inner")

    def __init__(self, name: str, opened: float) -> None:
        self.name, self.opened, self.inner = name, opened, 0.0


class Stage(ContextDecorator):
    """``with clock.stage(name):`` or ``@clock.stage(name)``. Holds no timing state itself (that is on the
    thread's stack), so one instance may be entered by many threads and recursively."""

    def __init__(self, clock: "StageClock", name: str) -> None:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"a stage needs a non-empty name, got {name!r}")
        self.clock, self.name = clock, name

    def __enter__(self) -> "Stage":
        self.clock._open(self.name)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.clock._close(self.name)


class StageClock:
    """Seconds and calls per stage name, exclusive of nested named stages (module docstring).

    ``clock``: the time source in seconds (tests pass a fake one); ``on_outermost_exit``: called, outside the
    lock, each time a thread's outermost stage ends (the process clock writes its record file there)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter,
                 on_outermost_exit: Callable[[], None] | None = None) -> None:
        self.clock, self.on_outermost_exit = clock, on_outermost_exit
        self.reset()

    def reset(self) -> None:
        """Forget every total and every open stage; the lifetime starts now. A new lock too: after a fork, the
        parent's may be held by a thread the child does not have."""
        self._lock = threading.Lock()
        self._seconds: dict[str, float] = {}
        self._calls: dict[str, int] = {}
        self._local = threading.local()
        self.started = self.clock()

    def stage(self, name: str) -> Stage:
        return Stage(self, name)

    def _stack(self) -> list[_Frame]:
        stack = getattr(self._local, "stack", None)
        if stack is None:
            stack = self._local.stack = []
        return stack

    def _open(self, name: str) -> None:
        self._stack().append(_Frame(name, self.clock()))

    def _close(self, name: str) -> None:
        now, stack = self.clock(), self._stack()
        if not stack:            # opened before a fork reset this record: the child never saw it open
            return
        if stack[-1].name != name:
            raise RuntimeError(f"stage {name!r} closed, but the innermost open stage is {stack[-1].name!r}")
        frame = stack.pop()
        elapsed = now - frame.opened
        with self._lock:
            self._seconds[name] = self._seconds.get(name, 0.0) + (elapsed - frame.inner)
            self._calls[name] = self._calls.get(name, 0) + 1
        if stack:
            stack[-1].inner += elapsed
        elif self.on_outermost_exit is not None:
            self.on_outermost_exit()

    def seconds(self) -> dict[str, float]:
        """Stage → seconds so far (closed stages only), a copy."""
        with self._lock:
            return dict(self._seconds)

    def calls(self) -> dict[str, int]:
        """Stage → how many times it was entered and left, a copy."""
        with self._lock:
            return dict(self._calls)

    def open_stages(self) -> list[str]:
        """This thread's open stages, outermost first."""
        return [f.name for f in self._stack()]

    def lifetime(self) -> float:
        """Seconds since this clock started (its creation or last :meth:`reset`)."""
        return self.clock() - self.started

    def snapshot(self) -> tuple[dict[str, float], dict[str, int]]:
        """(seconds, calls) now, for :meth:`since`."""
        with self._lock:
            return dict(self._seconds), dict(self._calls)

    def since(self, snapshot: tuple[dict[str, float], dict[str, int]]) -> tuple[dict[str, float], dict[str, int]]:
        """(seconds, calls) of the stages closed since ``snapshot``; stages not entered since are left out."""
        seconds0, calls0 = snapshot
        seconds1, calls1 = self.snapshot()
        calls = {k: n - calls0.get(k, 0) for k, n in calls1.items() if n - calls0.get(k, 0) > 0}
        return {k: seconds1[k] - seconds0.get(k, 0.0) for k in calls}, calls


def stage_record(seconds: Mapping[str, float], calls: Mapping[str, int], wall_seconds: float,
                 **fields: Any) -> dict[str, Any]:
    """The JSON record of some work that took ``wall_seconds``: ``{"seconds", "stages": {name: seconds},
    "calls": {name: n}, "not_in_any_stage": wall - sum of stages, **fields}`` (seconds rounded to 1 ms)."""
    stages = {k: round(float(v), 3) for k, v in sorted(seconds.items())}
    return {"seconds": round(float(wall_seconds), 3), "stages": stages,
            "calls": {k: int(calls.get(k, 0)) for k in stages},
            "not_in_any_stage": round(float(wall_seconds) - sum(stages.values()), 3), **fields}


def check_stage_record(record: Any, source: str, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """``record`` if it is a well-formed :func:`stage_record` (with the ``extra`` fields present), else
    ValueError naming ``source`` (the file) and the field."""

    def number(value: Any) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value \
            and abs(value) != float("inf")

    if not isinstance(record, dict):
        raise ValueError(f"{source}: not a stage record (a JSON object), got {type(record).__name__}")
    for field in ("seconds", "stages", "calls", *extra):
        if field not in record:
            raise ValueError(f"{source}: field {field!r} is missing")
    if not number(record["seconds"]) or record["seconds"] < 0:
        raise ValueError(f"{source}: field 'seconds' is {record['seconds']!r}, not a number of seconds >= 0")
    for field, check in (("stages", lambda v: number(v) and v >= 0),
                         ("calls", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0)):
        table = record[field]
        if not isinstance(table, dict):
            raise ValueError(f"{source}: field {field!r} is {type(table).__name__}, not an object name -> value")
        for name, value in table.items():
            if not check(value):
                raise ValueError(f"{source}: field '{field}.{name}' is {value!r}, not a count or seconds >= 0")
    return record


# --------------------------------------------------------------------------------------------- the process's clock

def _record_file() -> Path | None:
    folder = os.environ.get(RECORD_DIR_ENV)
    if not folder:
        return None
    return Path(folder) / f"process-{os.getpid()}-{int(PROCESS_STAGES.started * 1e6)}.json"


_last_flush = [-float("inf")]
_warned = [False]


def process_record() -> dict[str, Any]:
    """This process's whole record: :func:`stage_record` over its lifetime (since it imported this module, or
    since the fork), with ``pid``, ``role`` ("worker" for a multiprocessing child, else
    "main") and the stages still open in the calling thread."""
    seconds, calls = PROCESS_STAGES.snapshot()
    role = "worker" if multiprocessing.parent_process() is not None else "main"
    return stage_record(seconds, calls, PROCESS_STAGES.lifetime(), pid=os.getpid(), role=role,
                        open=PROCESS_STAGES.open_stages())


def flush_process_record(force: bool = False) -> Path | None:
    """Write :func:`process_record` to ``$CRT_STAGE_TIMING_DIR`` (nothing when it is unset); unless ``force``,
    at most once per :data:`FLUSH_SECONDS`. Returns the file written, if any."""
    now = time.monotonic()
    if not force and now - _last_flush[0] < FLUSH_SECONDS:
        return None
    _last_flush[0] = now
    path = _record_file()
    if path is None:
        return None
    tmp = path.with_name(f"{path.name}.{threading.get_ident()}.tmp")      # one per thread: no torn file
    try:
        tmp.write_text(json.dumps(process_record(), indent=1, sort_keys=True) + "\n", encoding="utf-8")
        tmp.replace(path)
    except OSError as err:             # no folder (the job has cleaned up), a full disk: the work goes on
        if not _warned[0]:
            _warned[0] = True
            warnings.warn(f"stage timing: cannot write this process's record {path} ({err}); the job's profile "
                          "will lack it", stacklevel=2)
        return None
    return path


def _flush_at_exit() -> None:
    flush_process_record(force=True)


PROCESS_STAGES = StageClock(on_outermost_exit=flush_process_record)
atexit.register(_flush_at_exit)


def _reset_after_fork() -> None:
    PROCESS_STAGES.reset()
    _last_flush[0] = -float("inf")


def _finalize_in_multiprocessing_child(_clock: StageClock) -> None:
    """A forked multiprocessing worker leaves through ``os._exit`` (no atexit); its finalizers still run."""
    multiprocessing.util.Finalize(None, _flush_at_exit, exitpriority=10)


os.register_at_fork(after_in_child=_reset_after_fork)
multiprocessing.util.register_after_fork(PROCESS_STAGES, _finalize_in_multiprocessing_child)


def stage(name: str) -> Stage:
    """A stage of this process's record: ``with stage(name):`` or ``@stage(name)`` (module docstring)."""
    return PROCESS_STAGES.stage(name)


def snapshot() -> tuple[dict[str, float], dict[str, int]]:
    """This process's (seconds, calls) now; :func:`stages_since` gives what was timed after it."""
    return PROCESS_STAGES.snapshot()


def stages_since(before: tuple[dict[str, float], dict[str, int]], wall_seconds: float,
                 **fields: Any) -> dict[str, Any]:
    """:func:`stage_record` of the stages this process closed since ``before`` (:func:`snapshot`), for work
    that took ``wall_seconds``."""
    seconds, calls = PROCESS_STAGES.since(before)
    return stage_record(seconds, calls, wall_seconds, **fields)

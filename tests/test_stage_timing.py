"""The stage clock (crt_core.stage_timing): exclusive nesting, calls, snapshots, threads, the record format and
its checks, the process record file and a forked worker's own record. Fake clocks only: no timing assertions."""
import json
import multiprocessing
import os
import threading
import warnings
from concurrent.futures import ProcessPoolExecutor

import pytest

from crt_core import stage_timing
from crt_core.stage_timing import StageClock, check_stage_record, stage_record


class FakeClock:
    """A clock that says what the test sets (seconds)."""

    def __init__(self, now: float = 0.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def test_a_nested_stage_counts_only_in_the_inner_one():
    t = FakeClock()
    clock = StageClock(clock=t)
    with clock.stage("outer"):
        t.now = 2.0
        with clock.stage("inner"):
            t.now = 5.0
        t.now = 6.0
        with clock.stage("inner"):
            t.now = 7.5
        t.now = 10.0
    assert clock.seconds() == {"outer": 5.5, "inner": 4.5}          # 10 - (3 + 1.5), 3 + 1.5
    assert clock.calls() == {"outer": 1, "inner": 2}
    assert sum(clock.seconds().values()) == 10.0                      # never more than the wall time


def test_a_stage_inside_itself_is_not_counted_twice():
    t = FakeClock()
    clock = StageClock(clock=t)
    with clock.stage("scoring"):
        t.now = 1.0
        with clock.stage("scoring"):
            t.now = 4.0
        t.now = 5.0
    assert clock.seconds() == {"scoring": 5.0} and clock.calls() == {"scoring": 2}


def test_the_decorator_times_each_call_and_an_exception_still_counts():
    t = FakeClock()
    clock = StageClock(clock=t)

    @clock.stage("work")
    def work(seconds, fail=False):
        t.now += seconds
        if fail:
            raise KeyError("boom")
        return seconds

    assert work(2.0) == 2.0
    with pytest.raises(KeyError):
        work(1.0, fail=True)
    assert clock.seconds() == {"work": 3.0} and clock.calls() == {"work": 2}
    assert clock.open_stages() == []


def test_since_a_snapshot_gives_only_what_closed_after_it():
    t = FakeClock()
    clock = StageClock(clock=t)
    with clock.stage("a"):
        t.now = 1.0
    before = clock.snapshot()
    with clock.stage("a"):
        t.now = 3.0
    with clock.stage("b"):
        t.now = 3.5
    seconds, calls = clock.since(before)
    assert seconds == {"a": 2.0, "b": 0.5} and calls == {"a": 1, "b": 1}


def test_closing_a_stage_that_is_not_the_innermost_is_an_error():
    clock = StageClock(clock=FakeClock())
    clock._open("a")
    clock._open("b")
    with pytest.raises(RuntimeError, match="'a' closed, but the innermost open stage is 'b'"):
        clock._close("a")


def test_each_thread_nests_its_own_stages():
    t = FakeClock()
    clock = StageClock(clock=t)
    opened, release = threading.Event(), threading.Event()

    def worker():
        with clock.stage("thread"):
            opened.set()
            release.wait(10)
            t.now = 4.0

    thread = threading.Thread(target=worker)
    thread.start()
    opened.wait(10)
    t.now = 1.0
    with clock.stage("main"):            # not nested in the other thread's open stage
        t.now = 3.0
    release.set()
    thread.join(10)
    assert clock.seconds() == {"thread": 4.0, "main": 2.0}


def test_the_outermost_exit_hook_runs_once_per_outermost_stage():
    seen = []
    clock = StageClock(clock=FakeClock(), on_outermost_exit=lambda: seen.append(1))
    with clock.stage("a"):
        with clock.stage("b"):
            pass
    with clock.stage("c"):
        pass
    assert len(seen) == 2


def test_a_record_says_what_no_stage_covers():
    record = stage_record({"training steps": 70.0, "validation": 20.0}, {"training steps": 50, "validation": 2},
                          100.0, run_id="r")
    assert record == {"seconds": 100.0, "stages": {"training steps": 70.0, "validation": 20.0},
                      "calls": {"training steps": 50, "validation": 2}, "not_in_any_stage": 10.0, "run_id": "r"}
    assert check_stage_record(record, "x.json", extra=("run_id",)) is record


@pytest.mark.parametrize("broken, field", [
    ({"stages": {}, "calls": {}}, "'seconds' is missing"),
    ({"seconds": -1, "stages": {}, "calls": {}}, "'seconds' is -1"),
    ({"seconds": 1, "stages": {"beam search": "3"}, "calls": {}}, "'stages.beam search' is '3'"),
    ({"seconds": 1, "stages": {"x": float("nan")}, "calls": {}}, "'stages.x' is nan"),
    ({"seconds": 1, "stages": {}, "calls": {"x": 1.5}}, "'calls.x' is 1.5"),
    ({"seconds": 1, "stages": [], "calls": {}}, "'stages' is list"),
    ([1, 2], "not a stage record"),
])
def test_a_malformed_record_names_the_file_and_the_field(broken, field):
    with pytest.raises(ValueError, match="run/stage_timing.json") as err:
        check_stage_record(broken, "run/stage_timing.json")
    assert field in str(err.value)


def test_the_process_record_is_written_where_the_job_asks(tmp_path, monkeypatch):
    monkeypatch.delenv(stage_timing.RECORD_DIR_ENV, raising=False)
    assert stage_timing.flush_process_record(force=True) is None          # nobody asked: no file
    (tmp_path / "01_nb").mkdir()
    monkeypatch.setenv(stage_timing.RECORD_DIR_ENV, str(tmp_path / "01_nb"))
    with stage_timing.stage("test stage"):
        pass
    path = stage_timing.flush_process_record(force=True)
    record = check_stage_record(json.loads(path.read_text()), str(path), extra=("pid", "role"))
    assert path.parent == tmp_path / "01_nb" and path.name.startswith("process-")
    assert record["role"] == "main" and record["calls"]["test stage"] >= 1
    assert record["not_in_any_stage"] == pytest.approx(record["seconds"] - sum(record["stages"].values()), abs=2e-3)


def test_a_record_that_cannot_be_written_warns_once_and_the_work_goes_on(tmp_path, monkeypatch):
    monkeypatch.setenv(stage_timing.RECORD_DIR_ENV, str(tmp_path / "cleaned up"))
    monkeypatch.setattr(stage_timing, "_warned", [False])
    with pytest.warns(UserWarning, match="cannot write this process's record"):
        assert stage_timing.flush_process_record(force=True) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stage_timing.flush_process_record(force=True) is None          # once
    assert not (tmp_path / "cleaned up").exists()


def _stages_in_worker():
    with stage_timing.stage("in the worker"):
        pass
    with stage_timing.stage("in the worker"):      # within FLUSH_SECONDS of the first: only the exit writes it
        pass
    return stage_timing.PROCESS_STAGES.calls()


@pytest.mark.parametrize("start", ["fork", "spawn"])   # rerank_runs forks its workers, parallel_runs spawns them
def test_a_worker_starts_empty_and_writes_its_own_record_at_exit(tmp_path, monkeypatch, start):
    monkeypatch.setenv(stage_timing.RECORD_DIR_ENV, str(tmp_path))
    with stage_timing.stage("only in the parent"):
        pass
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context(start)) as pool:
        calls = pool.submit(_stages_in_worker).result()
        pid = pool.submit(os.getpid).result()
    assert calls == {"in the worker": 2}                     # not the parent's totals
    files = list(tmp_path.glob(f"process-{pid}-*.json"))
    assert len(files) == 1, "the worker writes its record at exit (a forked one leaves through os._exit)"
    record = json.loads(files[0].read_text())
    assert record["role"] == "worker" and record["calls"] == {"in the worker": 2}

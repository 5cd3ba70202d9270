"""After SIGTERM to a two-worker ``crt grid``, none of its processes (the spawn workers, the resource tracker, Java,
the shared METEOR server) is alive 10 s later (issue 41: they used to be reparented to pid 1 and block forever).

The test waits on process state, never on a fixed time: it polls until both workers exist, then signals the grid
process (the one it launched, and only that one), then polls until every descendant it recorded is gone. The
descendants are recorded while they run (recursively, and again after each poll: once the grid is gone they are
reparented and no longer its children). psutil's process objects guard against a reused pid.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from crt_core.evaluation.lifetime import JOB_PID_ENV, job_owner, run_group, sigterm_raises
from crt_core.evaluation.meteor_server import IDLE_ENV, SERVER_ENV

psutil = pytest.importorskip("psutil")

REPO = Path(__file__).resolve().parents[1]
DEADLINE_S = 10.0              # the issue's: no process of the grid alive 10 s after the signal
STARTUP_S = 600.0              # generous: two spawn workers import torch on a busy 2-core machine


def _record(root, seen: dict) -> None:
    """Add every live descendant of ``root`` and of the processes already seen (reparented ones too)."""
    for parent in [root, *seen.values()]:
        try:
            for child in parent.children(recursive=True):
                seen.setdefault(child.pid, child)
        except psutil.Error:
            continue


def _alive(procs) -> list:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            continue
    return out


def _running(seen: dict, word: str) -> list:
    """The live recorded processes whose command line contains ``word``."""
    def has(p) -> bool:
        try:
            return word in " ".join(p.cmdline())
        except psutil.Error:
            return False
    return [p for p in _alive(seen.values()) if has(p)]


def _ready(seen: dict, sig: int, shared_meteor: str, runs: Path) -> bool:
    """Both spawn workers run; for SIGKILL both train (their run folders exist: their parent-death watch runs from
    then on); with the shared server, its METEOR JVM runs too (a worker has scored)."""
    return len(_running(seen, "spawn_main")) >= 2 \
        and (sig != signal.SIGKILL or len(list(runs.glob("*/run.json"))) >= 2) \
        and (shared_meteor == "0" or bool(_running(seen, "meteor-1.5.jar")))


def _describe(procs) -> list[str]:
    out = []
    for p in procs:
        try:
            out.append(f"{p.pid} {' '.join(p.cmdline())[:120]}")
        except psutil.Error:
            out.append(f"{p.pid} (gone)")
    return out


def _signal_and_wait(grid, root, seen: dict, sig: int) -> tuple[list, float]:
    """Send ``sig`` to the grid this test started (nothing else), then poll until none of it or its recorded
    descendants is alive, or DEADLINE_S passed → (those still alive, seconds since the signal)."""
    grid.send_signal(sig)
    t_signal = time.monotonic()
    while True:
        _record(root, seen)
        grid.poll()                                     # reap it: a zombie is not alive
        left = _alive([root, *seen.values()])
        elapsed = time.monotonic() - t_signal
        if not left or elapsed > DEADLINE_S:
            return left, elapsed
        time.sleep(0.1)


# SIGTERM as soon as both workers run (the issue's case); SIGTERM once the workers' shared METEOR server and its JVM
# run too (a worker has started scoring: the server, its Java and the workers' PTB Java must end as well); SIGKILL,
# which nothing can catch (the workers' parent-death watch ends them, the server follows its owner).
@pytest.mark.parametrize("sig, shared_meteor", [(signal.SIGTERM, "0"), (signal.SIGTERM, "1"), (signal.SIGKILL, "0")],
                         ids=["sigterm", "sigterm-shared-meteor", "sigkill"])
def test_a_signal_to_a_two_worker_grid_leaves_no_process_behind(smoke_dataset, tmp_path, tmp_path_factory, sig,
                                                                shared_meteor):
    base = tmp_path_factory.getbasetemp()
    sockets = tmp_path_factory.mktemp("sock")     # the shared server's socket: this test's own, not the suite's
    env = {k: v for k, v in os.environ.items() if k != JOB_PID_ENV}
    env.update({SERVER_ENV: shared_meteor, IDLE_ENV: "600", "TMPDIR": str(sockets), "PYTHONUNBUFFERED": "1"})
    cmd = [sys.executable, "-m", "crt_core.cli", "grid", "--profile", "smoke", "--method", "crt", "--method", "ort",
           "--condition", "g", "--results", str(tmp_path / "runs"),
           "--set", f"data.data_root={smoke_dataset}", "--set", f"features.cache_dir={base / 'crt-features'}",
           "--set", "train.parallel_runs=2", "--set", "train.threads=1"]
    log = open(tmp_path / "grid.log", "w")
    grid = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    root = psutil.Process(grid.pid)
    seen: dict = {}
    try:
        deadline = time.monotonic() + STARTUP_S
        while not _ready(seen, sig, shared_meteor, tmp_path / "runs"):      # wait for the state, not for a time
            assert grid.poll() is None, f"the grid ended before its workers ran: {(tmp_path / 'grid.log').read_text()}"
            assert time.monotonic() < deadline, f"not ready after {STARTUP_S:.0f} s: {_describe(seen.values())}"
            _record(root, seen)
            time.sleep(0.1)
        _record(root, seen)
        left, elapsed = _signal_and_wait(grid, root, seen, sig)
        print(f"{sig.name}, shared_meteor={shared_meteor}: {len(seen)} descendants recorded, none alive "
              f"{elapsed:.2f} s after the signal" if not left else f"alive after {elapsed:.1f} s: {_describe(left)}")
        assert not left, f"alive {elapsed:.1f} s after {sig.name}: {_describe(left)}"
        assert grid.wait(timeout=5) == -sig                 # ended as the signal ends a process
        if sig == signal.SIGTERM:
            log.flush()
            assert "crt grid: terminated (SIGTERM)" in (tmp_path / "grid.log").read_text()   # and said so
    finally:
        for p in _alive([root, *seen.values()]):            # a failed test leaves nothing of its own behind
            try:
                p.kill()
            except psutil.Error:
                pass
        grid.wait(timeout=30)
        log.close()


def test_a_java_wrapper_script_is_killed_with_its_process_group(tmp_path):
    """A ``java`` that is a script starting the real program as its child: a timeout kills both."""
    wrapper = tmp_path / "java"
    wrapper.write_text(f"#!/bin/sh\nsleep 300 &\necho $! > {tmp_path / 'child.pid'}\nwait\n")
    wrapper.chmod(0o755)
    with pytest.raises(subprocess.TimeoutExpired):
        run_group([str(wrapper)], b"", timeout=1.0)
    child = int((tmp_path / "child.pid").read_text())
    deadline = time.monotonic() + 10
    while psutil.pid_exists(child) and psutil.Process(child).status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, "the wrapper's child outlived the kill"
        time.sleep(0.05)


def test_sigterm_is_left_alone_outside_the_main_thread_and_the_job_owner_is_set_once(monkeypatch):
    monkeypatch.delenv(JOB_PID_ENV, raising=False)
    seen = []
    worker = threading.Thread(target=lambda: seen.append(sigterm_raises().__enter__()))
    worker.start()
    worker.join()
    assert seen == [False] and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    with sigterm_raises() as installed:
        assert installed and signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    assert JOB_PID_ENV not in os.environ
    with job_owner() as owner, job_owner() as inner:
        assert owner == inner == os.getpid() == int(os.environ[JOB_PID_ENV])
    assert JOB_PID_ENV not in os.environ


def test_sigterm_to_a_sequential_grid_ends_it_with_its_java_and_says_so(smoke_dataset, tmp_path, tmp_path_factory):
    """train.parallel_runs=1: the grid trains in its own process; SIGTERM closes its scorer's METEOR and ends it."""
    base = tmp_path_factory.getbasetemp()
    env = {k: v for k, v in os.environ.items() if k != JOB_PID_ENV}
    env.update({SERVER_ENV: "0", "PYTHONUNBUFFERED": "1"})
    cmd = [sys.executable, "-m", "crt_core.cli", "grid", "--profile", "smoke", "--method", "crt", "--condition", "g",
           "--results", str(tmp_path / "runs"), "--set", f"data.data_root={smoke_dataset}",
           "--set", f"features.cache_dir={base / 'crt-features'}", "--set", "train.parallel_runs=1",
           "--set", "train.threads=1"]
    log = open(tmp_path / "grid.log", "w")
    grid = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    root = psutil.Process(grid.pid)
    seen: dict = {}
    try:
        deadline = time.monotonic() + STARTUP_S
        while not list((tmp_path / "runs").glob("*/run.json")):     # training has begun: the handler is in place
            assert grid.poll() is None, (tmp_path / "grid.log").read_text()
            assert time.monotonic() < deadline, f"no run started after {STARTUP_S:.0f} s"
            _record(root, seen)
            time.sleep(0.1)
        left, _ = _signal_and_wait(grid, root, seen, signal.SIGTERM)
        assert not left, f"alive after SIGTERM: {_describe(left)}"
        assert grid.wait(timeout=5) == -signal.SIGTERM
        log.flush()
        assert "crt grid: terminated (SIGTERM); finished runs are kept" in (tmp_path / "grid.log").read_text()
    finally:
        for p in _alive([root, *seen.values()]):
            try:
                p.kill()
            except psutil.Error:
                pass
        grid.wait(timeout=30)
        log.close()

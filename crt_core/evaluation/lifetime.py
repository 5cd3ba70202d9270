"""No process of ours outlives the command that started it: Java process groups, a parent-death watch, SIGTERM as
an interrupt.

- Java runs in a session (and process group) of its own (:func:`start_group`): a ``java`` on PATH may be a wrapper
  script whose JVM is its child, and killing the script alone would leave the JVM running. Such a process is
  killed with its group (:func:`kill_group`), and every group this process started and has not reaped yet is
  killed by :func:`kill_all_groups` (at interpreter exit too). A terminal's Ctrl-C does not reach these groups;
  the Python side that started them ends them.
- :func:`watch_parent`: a daemon thread that notices when the process that started this one is gone (by any
  signal, SIGKILL included: this process is then reparented, so ``os.getppid()`` changes) and calls back.
- :func:`sigterm_raises`: while it is active (main thread only: a signal handler can be installed nowhere else),
  SIGTERM raises :class:`Terminated`, a ``KeyboardInterrupt``, so the cleanup inside the block runs as for Ctrl-C;
  when it leaves the block, one line says so and the signal is delivered again with its default action: the
  process ends as SIGTERM would have ended it (exit status 143), without the seconds of an interpreter's teardown.
  It replaces only the default action: a handler someone else installed (a Jupyter kernel's, say) is left alone,
  and SIGINT is never touched (Ctrl-C and a notebook's interrupt keep working: KeyboardInterrupt, exit 130).
- :data:`JOB_PID_ENV`: the pid of the command that owns a job's processes (:func:`job_owner` sets it for a block
  when unset): the shared METEOR server of :mod:`.meteor_server` exits when that process is gone, and any other
  process of the job (a notebook's kernel, a grid worker) then kills its Java groups.
"""
from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

JOB_PID_ENV = "CRT_JOB_PID"
_GROUPS: dict[int, subprocess.Popen] = {}       # leader pid -> its Popen, for every group started and not reaped
_JOB_WATCH: list[threading.Thread] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread while :func:`sigterm_raises` is active."""


def start_group(cmd: Sequence[str], **kwargs: Any) -> subprocess.Popen:
    """``subprocess.Popen(cmd, **kwargs)`` in a new session (its own process group), remembered until reaped."""
    proc = subprocess.Popen(list(cmd), start_new_session=True, **kwargs)
    _GROUPS[proc.pid] = proc
    _watch_job()
    return proc


def _watch_job() -> None:
    """Once per process of a job owned by another one (``$CRT_JOB_PID``: a notebook's kernel under ``crt
    reproduce``, a grid worker): a daemon thread that kills this process's groups once the owner is gone."""
    owner = os.environ.get(JOB_PID_ENV, "")
    if _JOB_WATCH or not owner.isdigit() or int(owner) == os.getpid():
        return

    def poll() -> None:
        while True:
            if not pid_alive(int(owner)):
                kill_all_groups()
            time.sleep(0.25)

    _JOB_WATCH.append(threading.Thread(target=poll, name="crt-job-watch", daemon=True))
    _JOB_WATCH[0].start()


def kill_group(proc: subprocess.Popen, wait: bool = True) -> None:
    """SIGKILL ``proc``'s whole process group (a wrapper script and its JVM) unless it was reaped already."""
    _GROUPS.pop(proc.pid, None)
    if proc.returncode is None:                  # not reaped: its pid still names its group
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
    if wait:
        with contextlib.suppress(ChildProcessError):
            proc.wait()


def reaped(proc: subprocess.Popen) -> None:
    """Forget ``proc`` (it ended and was waited for): its group id may be reused."""
    _GROUPS.pop(proc.pid, None)


def run_group(cmd: Sequence[str], input: bytes | None, timeout: float, **kwargs: Any
              ) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, input=..., capture_output=True, timeout=...)``, in a group of its own, killed with
    its group on a timeout or any exception (an interrupt included); raises ``subprocess.TimeoutExpired`` as
    ``subprocess.run`` does."""
    proc = start_group(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs)
    try:
        out, err = proc.communicate(input, timeout=timeout)
    except BaseException:
        kill_group(proc)
        raise
    reaped(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def kill_all_groups() -> int:
    """SIGKILL every process group this process started and has not reaped; returns how many. Safe from a
    signal handler or another thread (no wait, no lock)."""
    procs = list(_GROUPS.values())
    for proc in procs:
        kill_group(proc, wait=False)
    return len(procs)


atexit.register(kill_all_groups)


def exit_now(code: int) -> None:
    """Kill this process's Java groups and leave at once (no cleanup handler of anyone else runs)."""
    kill_all_groups()
    os._exit(code)


def watch_parent(on_death: Callable[[], Any], parent: int | None = None, interval: float = 0.25
                 ) -> threading.Thread:
    """A daemon thread calling ``on_death()`` once process ``parent`` (default: the parent this process has now)
    is no longer this process's parent: at once when it is gone already (it died while this one started)."""
    parent = os.getppid() if parent is None else parent

    def poll() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        on_death()

    thread = threading.Thread(target=poll, name="crt-parent-watch", daemon=True)
    thread.start()
    return thread


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux's /proc; elsewhere a zombie counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rpartition(b")")[2].split()[0] not in (b"Z", b"X")
    except (OSError, IndexError):
        return True


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated(f"signal {signum}")


@contextlib.contextmanager
def sigterm_raises(message: str | None = None) -> Iterator[bool]:
    """SIGTERM raises :class:`Terminated` inside the block (yields True), where this is the main thread and
    SIGTERM has its default action; otherwise nothing changes (yields False). A Terminated leaving the block
    prints ``message`` (if any) on stderr and ends the process by SIGTERM."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield False
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield True
    except Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if message:
            print(message, file=sys.stderr)
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os.kill(os.getpid(), signal.SIGTERM)     # the default action: the process ends here
        raise                                    # (only if SIGTERM is blocked)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def job_owner() -> Iterator[int]:
    """``$CRT_JOB_PID`` = this process inside the block when unset (yields the owner's pid)."""
    current = os.environ.get(JOB_PID_ENV, "")
    if current.isdigit():
        yield int(current)
        return
    os.environ[JOB_PID_ENV] = str(os.getpid())
    try:
        yield os.getpid()
    finally:
        os.environ.pop(JOB_PID_ENV, None)

"""One process per run folder: an atomic lock file holding the owner's pid and host.

    with run_lock(run_dir):
        ...train...

The lock is ``RUN/.lock``, a small JSON file ``{"pid", "host", "since"}``. It is created atomically (written to
a temporary name, then hard-linked to ``.lock``, which fails when the lock exists), so it is either absent or
complete. A second process finding it raises :class:`RunLocked` (a user error: exit 2) naming the owner. A lock
whose owner is gone is *stale* and is taken over: same host and the pid no longer exists (``os.kill(pid, 0)``).
A lock from another host is never taken over automatically (we cannot tell whether its owner lives); the message
says which file to delete.
"""
from __future__ import annotations

import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from crt_core.errors import UserError

LOCK_NAME = ".lock"


class RunLocked(UserError):
    """Another live process holds the run folder's lock."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # exists, owned by someone else
        return True
    return True


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _is_stale(owner: dict | None) -> bool:
    if owner is None:
        return True           # unreadable: never written by run_lock (which writes before linking)
    try:
        pid = int(owner["pid"])
    except (KeyError, TypeError, ValueError):
        return True
    return owner.get("host") == socket.gethostname() and not _pid_alive(pid)


def acquire(run_dir: str | Path) -> Path:
    """Take ``run_dir``'s lock (creating the folder); :class:`RunLocked` if a live process holds it."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_NAME
    me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S")}
    tmp = run_dir / f".lock.{me['pid']}.tmp"
    tmp.write_text(json.dumps(me), encoding="utf-8")
    try:
        for _ in range(2):
            try:
                os.link(tmp, path)
                return path
            except FileExistsError:
                owner = _read(path)
                if not _is_stale(owner):
                    raise RunLocked(
                        f"{run_dir}: run folder is in use by pid {owner.get('pid')} on host {owner.get('host')} "
                        f"(since {owner.get('since')}); wait for it to finish, or delete {path} if that process "
                        f"is gone") from None
                try:
                    path.unlink()     # stale: its owner is dead
                except FileNotFoundError:
                    pass
        raise RunLocked(f"{run_dir}: could not take the lock {path} (another process keeps taking it)")
    finally:
        tmp.unlink(missing_ok=True)


def release(path: Path) -> None:
    """Remove the lock if it is still ours."""
    owner = _read(path)
    if owner is not None and owner.get("pid") == os.getpid() and owner.get("host") == socket.gethostname():
        path.unlink(missing_ok=True)


@contextmanager
def run_lock(run_dir: str | Path, enabled: bool = True) -> Iterator[None]:
    """Hold ``run_dir``'s lock for the block (no-op when not ``enabled``, e.g. DDP ranks > 0)."""
    if not enabled:
        yield
        return
    path = acquire(run_dir)
    try:
        yield
    finally:
        release(path)

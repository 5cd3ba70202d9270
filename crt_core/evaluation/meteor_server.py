"""One METEOR process shared by every process of a job: a small server around :class:`~.java.Meteor` on a Unix
socket, and :class:`SharedMeteor`, its client with Meteor's ``score`` interface.

Why: METEOR 1.5 loads its 62 MB English paraphrase table at every start, about 8-9 s of one core (measured on the
2-core AVX2 machine: user 8.5 s per start, whatever the JVM flags). The main job and the test suite score in many
processes (each notebook's kernel, each grid worker, each test that trains a run), so most of their Java time is
the same table loaded again. With ``$CRT_METEOR_SERVER=1`` (``make test`` and ``make paper`` set it),
:class:`~.metrics.Scorer` asks the shared server instead; the scores are the same (the same jar, flags and
protocol: the server only relays), and a parity test pins it.

- The server (``python -m crt_core.evaluation.meteor_server SOCKET``) answers one request per connection, in the
  order they come: a JSON line ``{"candidates": [...], "references": [[...], ...]}`` → ``{"corpus": x,
  "per_sample": [...]}`` or ``{"error": "..."}``. It exits after ``$CRT_METEOR_SERVER_IDLE`` seconds without a
  request (default 60), when its METEOR process dies, or within a second of the job's owner ending (``--owner``:
  the client's ``$CRT_JOB_PID``, else the client itself; :mod:`.lifetime`), and removes its socket.
- The client connects to the socket named after the user, the Java executable and the jar
  (:func:`socket_path`); when nothing answers there it starts the server, under a file lock so that two
  processes never start two, and waits until the socket accepts (no fixed sleep). A server that fails raises
  :class:`~crt_core.errors.JavaError` naming its log file.
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from crt_core.errors import JavaError, UserError
from crt_core.evaluation.java import Meteor, pycocoevalcap_dir, java_timeout, require_java, seconds_from_env
from crt_core.evaluation.lifetime import JOB_PID_ENV, pid_alive, sigterm_raises
from crt_core.stage_timing import JAVA, RECORD_DIR_ENV, stage

SERVER_ENV = "CRT_METEOR_SERVER"          # "1": Scorer uses the shared server
IDLE_ENV = "CRT_METEOR_SERVER_IDLE"       # seconds without a request before the server exits
DEFAULT_IDLE_S = 60.0
PROTOCOL = 1                              # part of the socket's name: a server of another protocol is never asked


def shared_meteor_wanted() -> bool:
    """True when ``$CRT_METEOR_SERVER`` is "1" (anything else but empty or "0" is an error naming the variable)."""
    raw = os.environ.get(SERVER_ENV, "").strip()
    if raw in ("", "0"):
        return False
    if raw == "1":
        return True
    raise UserError(f"${SERVER_ENV}={raw!r}: must be 1 (share one METEOR process) or 0 / unset")


def idle_seconds() -> float:
    """Seconds without a request before the server exits: ``$CRT_METEOR_SERVER_IDLE`` (default 60)."""
    return seconds_from_env(IDLE_ENV, DEFAULT_IDLE_S)


def socket_path(java_path: str) -> Path:
    """The server's socket for this user, Java executable and METEOR jar (a short path: Unix sockets allow ~100
    bytes)."""
    jar = pycocoevalcap_dir() / "meteor" / "meteor-1.5.jar"
    size = jar.stat().st_size if jar.is_file() else 0
    key = hashlib.sha256(f"{PROTOCOL}\n{java_path}\n{jar}\n{size}".encode()).hexdigest()
    return Path(tempfile.gettempdir()) / f"crt-meteor-{os.getuid()}-{key[:12]}.sock"


# ------------------------------------------------------------------------------------------------------ server

def _send(conn: socket.socket, message: dict) -> None:
    conn.sendall(json.dumps(message).encode("utf-8") + b"\n")


def _read_line(conn: socket.socket) -> bytes:
    chunks = []
    while True:
        chunk = conn.recv(1 << 16)
        if not chunk:
            break
        chunks.append(chunk)
        if chunk.endswith(b"\n"):
            break
    return b"".join(chunks)


def _unlink_own(path: Path, inode: int) -> None:
    """Remove the socket at ``path`` if it is still this server's (a successor may have bound a new one)."""
    with contextlib.suppress(OSError):
        if path.stat().st_ino == inode:
            path.unlink()


def serve(path: Path, java: str = "java", idle: float | None = None, owner: int | None = None) -> int:
    """Run the server on ``path`` until idle, its METEOR process fails or process ``owner`` is gone (the
    connections already queued are answered first); returns the exit code."""
    idle = idle_seconds() if idle is None else idle
    meteor = Meteor(java=java)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
    listener.bind(str(path))
    inode = path.stat().st_ino
    listener.listen(64)
    listener.settimeout(min(idle, 0.5))
    code, last, draining = 0, time.monotonic(), False
    try:
        while True:
            if not draining and owner is not None and not pid_alive(owner):
                _unlink_own(path, inode)              # new clients start a new server; the queued ones are answered
                listener.settimeout(0.0)
                draining = True
            try:
                conn, _ = listener.accept()
            except (socket.timeout, BlockingIOError):
                if draining or time.monotonic() - last >= idle:
                    break                                                 # idle, or the owner gone: done
                continue
            last = time.monotonic()
            with conn:
                conn.settimeout(java_timeout())
                try:
                    request = json.loads(_read_line(conn).decode("utf-8"))
                    corpus, per = meteor.score(request["candidates"], request["references"])
                    _send(conn, {"corpus": corpus, "per_sample": per})
                except (JavaError, RuntimeError) as err:                  # METEOR itself failed: stop serving
                    with contextlib.suppress(OSError):
                        _send(conn, {"error": str(err)})
                    code = 1
                    break
                except (ValueError, KeyError, TypeError, OSError) as err:  # a bad request or a client gone
                    with contextlib.suppress(OSError):
                        _send(conn, {"error": f"bad request: {err}"})
    finally:
        listener.close()
        _unlink_own(path, inode)
        meteor.close()
    return code


# ------------------------------------------------------------------------------------------------------ client

class SharedMeteor:
    """:class:`~.java.Meteor`'s ``score`` through the shared server; ``close()`` leaves the server running."""

    def __init__(self, java: str = "java") -> None:
        self.java = require_java(java)
        self.path = socket_path(self.java)

    def _connect(self) -> socket.socket | None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.connect(str(self.path))
            return sock
        except (FileNotFoundError, ConnectionRefusedError):
            sock.close()
            return None

    def _start_server(self) -> socket.socket:
        log = self.path.with_suffix(".log")
        with open(self.path.with_suffix(".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)                 # one starter at a time; the others find its socket
            sock = self._connect()
            if sock is not None:
                return sock
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()                           # a stale socket of a server that died
            env = {k: v for k, v in os.environ.items() if k != RECORD_DIR_ENV}   # it outlives the notebook
            with open(log, "w") as out:
                owner = os.environ.get(JOB_PID_ENV, "").strip() or str(os.getpid())  # it ends with the job
                proc = subprocess.Popen([sys.executable, "-m", "crt_core.evaluation.meteor_server", str(self.path),
                                         "--java", self.java, "--owner", owner], stdin=subprocess.DEVNULL, stdout=out,
                                        stderr=subprocess.STDOUT, start_new_session=True, close_fds=True, env=env)
            deadline = time.monotonic() + java_timeout()
            while time.monotonic() < deadline:              # wait for the socket, or for the server to fail
                sock = self._connect()
                if sock is not None:
                    return sock
                if proc.poll() is not None:
                    break
                time.sleep(0.05)
            raise JavaError(f"shared METEOR server did not start (exit code {proc.poll()}); see {log}")

    @stage(JAVA)
    def score(self, candidates: Sequence[str], references: Sequence[Sequence[str]]) -> tuple[float, list[float]]:
        """Corpus METEOR and per-sample scores, as :meth:`Meteor.score`."""
        if len(candidates) != len(references):
            raise ValueError(f"{len(candidates)} candidates but {len(references)} reference lists")
        sock = self._connect() or self._start_server()
        with sock:
            sock.settimeout(java_timeout() * 2)                # a queue behind another client's request
            _send(sock, {"candidates": list(candidates), "references": [list(r) for r in references]})
            sock.shutdown(socket.SHUT_WR)
            raw = _read_line(sock)
        if not raw:
            raise JavaError(f"shared METEOR server closed the connection without an answer; see "
                            f"{self.path.with_suffix('.log')}")
        try:
            answer = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            raise JavaError(f"shared METEOR server sent a malformed answer ({raw[:80]!r}); see "
                            f"{self.path.with_suffix('.log')}") from None
        if "error" in answer:
            raise JavaError(f"shared METEOR server (log {self.path.with_suffix('.log')}): {answer['error']}")
        return float(answer["corpus"]), [float(v) for v in answer["per_sample"]]

    def close(self) -> None:
        """Nothing to release: the server exits when idle."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="the shared METEOR server (crt_core.evaluation.meteor_server)")
    parser.add_argument("socket", type=Path)
    parser.add_argument("--java", default="java")
    parser.add_argument("--idle", type=float, default=None, help=f"seconds (default ${IDLE_ENV} or 60)")
    parser.add_argument("--owner", type=int, default=None, help="exit once this process is gone")
    args = parser.parse_args(argv)
    with sigterm_raises():                     # SIGTERM: the finally of serve() ends METEOR first
        return serve(args.socket, args.java, args.idle, args.owner)


if __name__ == "__main__":
    sys.exit(main())

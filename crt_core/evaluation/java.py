"""The Java side of the coco-caption metrics: finding Java, the PTB tokenizer and a long-lived METEOR process.

The drivers are written here rather than taken from pycocoevalcap's wrappers: those write temporary files into
the package folder, cannot report a dropped line (a silent misalignment of sentences and ids), and METEOR's
wrapper has no ``close()`` and can dead-lock in ``__del__`` after an error. The jars, flags, punctuation list
and protocol are pycocoevalcap's own (see :mod:`.metrics` for the whole pipeline).
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pycocoevalcap
from pycocoevalcap.tokenizer.ptbtokenizer import PUNCTUATIONS, STANFORD_CORENLP_3_4_1_JAR

from crt_core.errors import JavaError, UserError
from crt_core.evaluation.lifetime import kill_group, reaped, run_group, start_group
from crt_core.stage_timing import JAVA, stage

JAVA_TIMEOUT_ENV = "CRT_JAVA_TIMEOUT"
DEFAULT_JAVA_TIMEOUT_S = 600.0

_FIX = (f"install Java 17 (e.g. apt-get install openjdk-17-jre-headless) or put a working `java` first on "
        f"PATH; raise ${JAVA_TIMEOUT_ENV} (seconds) if the machine is just slow")


def seconds_from_env(name: str, default: float) -> float:
    """A positive number of seconds from ``$name`` (``default`` when unset or empty); UserError naming the
    variable otherwise."""
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        value = float(raw)
    except ValueError:
        raise UserError(f"${name}={raw!r}: must be a number of seconds") from None
    if not 0 < value < float("inf"):
        raise UserError(f"${name}={raw!r}: must be a finite number of seconds > 0")
    return value


def java_timeout() -> float:
    """Seconds one Java call may take: ``$CRT_JAVA_TIMEOUT`` (default 600; a METEOR call covers one whole
    scoring request, a PTB call one tokenisation of all sentences)."""
    return seconds_from_env(JAVA_TIMEOUT_ENV, DEFAULT_JAVA_TIMEOUT_S)


# ----------------------------------------------------------------------------------------------------------------
# Java helpers


def pycocoevalcap_dir() -> Path:
    return Path(next(iter(pycocoevalcap.__path__))).resolve()


def require_java(java: str = "java") -> str:
    """Absolute path of the ``java`` executable, or a clear error (PTBTokenizer and METEOR need it)."""
    path = shutil.which(java)
    if path is None:
        raise JavaError(f"{java!r} not found on PATH: pycocoevalcap's PTBTokenizer and METEOR need Java "
                        "(Java 17 is known to work); install it (apt-get install openjdk-17-jre-headless)")
    return path


def java_major_version(java: str = "java") -> int | None:
    """The major version of ``java`` (8 for ``1.8.0_x``, 17 for ``17.0.x``), or None when it cannot be run."""
    if shutil.which(java) is None:
        return None
    try:
        out = run_group([java, "-version"], None, 60)                  # a wrapper script: killed with its group
    except (OSError, subprocess.TimeoutExpired):
        return None
    return parse_java_version((out.stderr + out.stdout).decode("utf-8", "replace"))


def parse_java_version(text: str) -> int | None:
    """Major version from ``java -version`` output: ``"1.8.0_292"`` → 8, ``"17.0.15"`` → 17."""
    match = re.search(r'version "(\d+)(?:\.(\d+))?', text)
    if not match:
        return None
    major = int(match.group(1))
    if major == 1 and match.group(2) is not None:
        major = int(match.group(2))
    return major


_LINE_BREAKS = re.compile(r"[\r\n\v\f\x1c\x1d\x1e\x85\u2028\u2029]")


@stage(JAVA)
def ptb_tokenize(sentences: Sequence[str], java: str = "java") -> list[str]:
    """coco-caption's PTB tokenisation of many sentences in one Java start: lower case, punctuation dropped.

    Same jar (CoreNLP 3.4.1 from pycocoevalcap), flags and punctuation list as pycocoevalcap's PTBTokenizer;
    input goes through stdin, one sentence a line, and the output must have exactly one line per sentence.
    """
    if not sentences:
        return []
    java_path = require_java(java)
    jar = pycocoevalcap_dir() / "tokenizer" / STANFORD_CORENLP_3_4_1_JAR
    if not jar.is_file():
        raise JavaError(f"PTBTokenizer jar missing: {jar} (reinstall pycocoevalcap)")
    lines = [_LINE_BREAKS.sub(" ", s) for s in sentences]
    cmd = [java_path, "-cp", str(jar), "edu.stanford.nlp.process.PTBTokenizer", "-preserveLines", "-lowerCase",
           "-encoding", "utf-8"]
    timeout = java_timeout()
    try:
        proc = run_group(cmd, "\n".join(lines).encode("utf-8") + b"\n", timeout)   # killed with its group
    except subprocess.TimeoutExpired:
        raise JavaError(f"PTBTokenizer ({java_path}) did not finish within {timeout:g} s and was killed: "
                        f"{_FIX}") from None
    except OSError as err:
        raise JavaError(f"PTBTokenizer: cannot start {java_path} ({err}): {_FIX}") from None
    if proc.returncode != 0:
        raise JavaError(f"PTBTokenizer ({java_path}) failed (exit {proc.returncode}): "
                        f"{proc.stderr.decode('utf-8', 'replace')[-500:].strip()}; {_FIX}")
    out = proc.stdout.decode("utf-8").split("\n")
    if out and out[-1] == "":
        out = out[:-1]
    if len(out) != len(lines):
        raise RuntimeError(f"PTBTokenizer returned {len(out)} lines for {len(lines)} sentences; "
                           "refusing to guess the alignment")
    punct = set(PUNCTUATIONS)
    return [" ".join(w for w in line.rstrip().split(" ") if w and w not in punct) for line in out]


# ----------------------------------------------------------------------------------------------------------------
# METEOR


class Meteor:
    """A long-lived METEOR 1.5 process (pycocoevalcap's jar and command); ``close()`` or use as a context manager.

    Protocol (as pycocoevalcap's wrapper): ``SCORE ||| ref_1 ||| ... ||| ref_n ||| hyp`` returns a statistics
    line per sample; ``EVAL ||| stats_1 ||| ... ||| stats_m`` returns m per-sample scores and the corpus score.
    """

    @stage(JAVA)                          # the JVM's start (about 7-10 s)
    def __init__(self, java: str = "java", max_heap: str = "2G") -> None:
        java_path = require_java(java)
        meteor_dir = pycocoevalcap_dir() / "meteor"
        jar = meteor_dir / "meteor-1.5.jar"
        if not jar.is_file():
            raise JavaError(f"METEOR jar missing: {jar} (reinstall pycocoevalcap)")
        self._stderr = tempfile.TemporaryFile()
        self._java, self._timed_out = java_path, False
        try:
            self._proc: subprocess.Popen | None = start_group(      # own group: killed with it (lifetime)
                [java_path, "-jar", f"-Xmx{max_heap}", jar.name, "-", "-", "-stdio", "-l", "en", "-norm"],
                cwd=meteor_dir, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr)
        except OSError as err:
            self._proc = None
            raise JavaError(f"METEOR: cannot start {java_path} ({err}): {_FIX}") from None

    def _ask(self, line: str) -> str:
        proc = self._proc
        if proc is None:
            raise RuntimeError("METEOR scorer is closed")
        try:
            proc.stdin.write(line.encode("utf-8") + b"\n")
            proc.stdin.flush()
            answer = proc.stdout.readline()
        except (BrokenPipeError, OSError) as err:
            raise self._died(f"write failed: {err}") from None
        if not answer:
            raise self._died("no answer")
        return answer.decode("utf-8").strip()

    def _died(self, what: str) -> RuntimeError:
        proc = self._proc
        code = proc.poll() if proc is not None else None
        self._stderr.seek(0)
        err = self._stderr.read().decode("utf-8", "replace")[-500:].strip()
        self.close()
        if self._timed_out:
            return JavaError(f"METEOR ({self._java}) did not answer within {java_timeout():g} s and was killed: "
                             f"{_FIX}")
        return JavaError(f"METEOR process ({self._java}) failed ({what}; exit code {code}): {err}; {_FIX}")

    def _kill_hung(self) -> None:
        proc = self._proc
        if proc is not None and proc.poll() is None:
            self._timed_out = True
            kill_group(proc, wait=False)

    @stage(JAVA)
    def score(self, candidates: Sequence[str], references: Sequence[Sequence[str]]) -> tuple[float, list[float]]:
        """Corpus METEOR and per-sample scores for tokenised candidates and their references."""
        if len(candidates) != len(references):
            raise ValueError(f"{len(candidates)} candidates but {len(references)} reference lists")

        def clean(text: str) -> str:
            return " ".join(text.replace("|||", " ").split())

        watchdog = threading.Timer(java_timeout(), self._kill_hung)   # a hung JVM: kill it, readline returns b""
        watchdog.daemon = True
        watchdog.start()
        try:
            stats = [self._ask(" ||| ".join(["SCORE", *(clean(r) for r in refs), clean(cand)]))
                     for cand, refs in zip(candidates, references)]
            first = self._ask(" ||| ".join(["EVAL", *stats]))
            answers = [first] + [self._ask_more() for _ in range(len(stats))]
        finally:
            watchdog.cancel()
        try:
            values = [float(a) for a in answers]
        except ValueError:
            raise self._died(f"unexpected answer {answers[:3]}") from None
        return values[-1], values[:-1]

    def _ask_more(self) -> str:
        answer = self._proc.stdout.readline() if self._proc is not None else b""
        if not answer:
            raise self._died("missing score line")
        return answer.decode("utf-8").strip()

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        with contextlib.suppress(OSError):
            proc.stdin.close()
        try:                        # METEOR ends at EOF once loaded; every answer is in, so a kill loses nothing
            proc.wait(timeout=1)
            reaped(proc)
        except subprocess.TimeoutExpired:
            kill_group(proc)
        with contextlib.suppress(OSError):
            proc.stdout.close()
        self._stderr.close()

    def __enter__(self) -> "Meteor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

"""SPICE, real or absent: it runs only when the two Stanford CoreNLP 3.6.0 jars are present.

On Java ≥ 9 spice-1.0.jar is started with ``--add-opens`` flags and without ``-cache`` (docs/design.md §2).
When it cannot run, :func:`spice_status` says why and :mod:`.metrics` reports SPICE as NaN with that reason:
never 0, never another metric in its place.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from crt_core.errors import JavaError
from crt_core.evaluation.java import pycocoevalcap_dir, java_major_version, java_timeout, require_java
from crt_core.evaluation.lifetime import run_group
from crt_core.paths import display_path
from crt_core.stage_timing import JAVA, stage

CORENLP_JARS: tuple[str, ...] = ("stanford-corenlp-3.6.0.jar", "stanford-corenlp-3.6.0-models.jar")
SPICE_JAR = "spice-1.0.jar"
SPICE_MAIN_CLASS = "edu.anu.spice.SpiceScorer"   # the Main-Class of spice-1.0.jar's manifest
SPICE_LIB_ENV = "CRT_SPICE_LIB"
# Packages SPICE (its LMDB/FST cache and CoreNLP) reflects into; Java 17 refuses that unless they are opened.
SPICE_ADD_OPENS: tuple[str, ...] = ("java.lang", "java.math", "java.util", "java.util.concurrent", "java.net",
                                    "java.text")
FETCH_HINT = ("run `python data_scripts/fetch_spice_jars.py` when online, or copy the two jars from "
              "stanford-corenlp-full-2015-12-09.zip (nlp.stanford.edu) into that folder, or point the "
              f"{SPICE_LIB_ENV} environment variable at a folder holding them")


# ----------------------------------------------------------------------------------------------------------------
# SPICE


def spice_lib_dir() -> Path:
    """Where the CoreNLP 3.6.0 jars are looked for: ``$CRT_SPICE_LIB`` if set, else pycocoevalcap's spice/lib."""
    env = os.environ.get(SPICE_LIB_ENV)
    if env:
        return Path(env).expanduser()
    return pycocoevalcap_dir() / "spice" / "lib"


def spice_status(lib_dir: str | Path | None = None, java: str = "java") -> tuple[bool, str]:
    """``(available, reason)``: can SPICE really run? It needs Java, spice-1.0.jar and both CoreNLP 3.6.0 jars."""
    lib = Path(lib_dir) if lib_dir is not None else spice_lib_dir()
    if shutil.which(java) is None:
        return False, f"SPICE unavailable: {java!r} not found on PATH"
    spice_jar = pycocoevalcap_dir() / "spice" / SPICE_JAR
    if not spice_jar.is_file():
        return False, f"SPICE unavailable: {display_path(spice_jar)} is missing (reinstall pycocoevalcap)"
    if not lib.is_dir():
        return False, f"SPICE unavailable: CoreNLP folder {display_path(lib)} does not exist; {FETCH_HINT}"
    missing = [name for name in CORENLP_JARS if not (lib / name).is_file()]
    if missing:
        return False, f"SPICE unavailable: {', '.join(missing)} not found in {display_path(lib)}; {FETCH_HINT}"
    return True, f"ok: SPICE 1.0 with Stanford CoreNLP 3.6.0 from {display_path(lib)}"


def spice_command(spice_jar: str | Path, corenlp_dir: str | Path, in_file: str | Path, out_file: str | Path, *,
                  java: str = "java", java_major: int | None = 17, cache_dir: str | Path | None = None,
                  max_heap: str = "8G", support_lib: str | Path | None = None) -> list[str]:
    """The SPICE command line, built without running anything.

    Explicit class path (``spice_jar``, the two CoreNLP jars from ``corenlp_dir``, and ``support_lib/*`` for the
    other jars SPICE ships, default: the folder ``lib`` beside ``spice_jar``) instead of ``-jar``, so the CoreNLP
    jars may live elsewhere. On Java ≥ 9 (or unknown) the ``--add-opens`` flags of :data:`SPICE_ADD_OPENS` are
    added; ``-cache`` is passed only when ``cache_dir`` is given (the default drops it, the Java-17-safe choice).
    """
    spice_jar = Path(spice_jar)
    corenlp_dir = Path(corenlp_dir)
    support = Path(support_lib) if support_lib is not None else spice_jar.parent / "lib"
    classpath = os.pathsep.join([str(spice_jar), *(str(corenlp_dir / name) for name in CORENLP_JARS),
                                 str(support / "*")])
    cmd = [java, f"-Xmx{max_heap}"]
    if java_major is None or java_major >= 9:
        for package in SPICE_ADD_OPENS:
            cmd += ["--add-opens", f"java.base/{package}=ALL-UNNAMED"]
    cmd += ["-cp", classpath, SPICE_MAIN_CLASS, str(in_file)]
    if cache_dir is not None:
        cmd += ["-cache", str(cache_dir)]
    cmd += ["-out", str(out_file), "-subset", "-silent"]
    return cmd


@stage(JAVA)
def run_spice(candidates: Mapping[str, str], references: Mapping[str, list[str]], lib_dir: str | Path | None = None,
              java: str = "java", timeout: float | None = None) -> tuple[float, dict[str, float], str]:
    """Run SPICE on tokenised text: (mean F, per-sample F, note). Raises RuntimeError when the jar fails.

    A sample whose F is undefined (no tuples on a side, e.g. an empty candidate) counts as 0, the F-score of
    matching nothing; the note says how many.
    """
    available, reason = spice_status(lib_dir, java)
    if not available:
        raise RuntimeError(reason)
    lib = Path(lib_dir) if lib_dir is not None else spice_lib_dir()
    spice_jar = pycocoevalcap_dir() / "spice" / SPICE_JAR
    ids = list(candidates)
    with tempfile.TemporaryDirectory(prefix="crt_spice_") as tmp:
        in_file, out_file = Path(tmp) / "input.json", Path(tmp) / "output.json"
        in_file.write_text(json.dumps([{"image_id": k, "test": candidates[k], "refs": list(references[k])}
                                       for k in ids]), encoding="utf-8")
        cmd = spice_command(spice_jar, lib, in_file, out_file, java=require_java(java),
                            java_major=java_major_version(java))

        timeout = java_timeout() if timeout is None else timeout
        try:
            proc = run_group(cmd, None, timeout, cwd=spice_jar.parent)     # killed with its group, never orphaned
        except subprocess.TimeoutExpired:
            raise JavaError(f"SPICE timed out after {timeout:g} s and was killed (raise $CRT_JAVA_TIMEOUT if the "
                            f"machine is just slow)") from None
        if proc.returncode != 0 or not out_file.is_file():
            raise RuntimeError(f"SPICE failed (exit {proc.returncode}): "
                               f"{proc.stderr.decode('utf-8', 'replace')[-2000:]}")
        results = json.loads(out_file.read_text(encoding="utf-8"))
    by_id = {str(item["image_id"]): item["scores"]["All"]["f"] for item in results}
    lost = [k for k in ids if k not in by_id]
    if lost:
        raise RuntimeError(f"SPICE output lacks {len(lost)} id(s), e.g. {lost[:3]}")
    per: dict[str, float] = {}
    undefined = 0
    for k in ids:
        try:
            value = float(by_id[k])
        except (TypeError, ValueError):
            value = float("nan")
        if math.isnan(value):
            undefined += 1
            value = 0.0
        per[k] = value
    note = f" ({undefined} sample(s) with undefined F counted as 0)" if undefined else ""
    return float(np.mean(list(per.values()))), per, note

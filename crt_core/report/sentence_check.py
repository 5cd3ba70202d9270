"""Checks that a generated sentence says only what its record holds, and that no hand-written line types a
result or a paper value.

Every sentence about results (a notebook's takeaways, a README block, a table note) is filled from numbers by
code (:mod:`.takeaways`, :mod:`.readme_results`, :mod:`crt_core.jobs.job_timing`). These checks make that
testable:

- :func:`unsupported_numbers`: every number written in a sentence must be one of the record's values (or a
  value derived from them that the caller names), shown at the precision written: "93.7" matches 93.70079,
  "94%" matches a share of 0.9412 or a percentage of 94.1. Numbers that are part of a name ("BLEU-4",
  "(g)", "s0", "e-35" of a written exponent) are not numbers of the sentence.
- :func:`wrong_comparisons`: every "A is above / is below / is level with ... B", "raises ... from A to B" and
  "lowers ... from A to B" must agree with A and B as written.
- :func:`typed_values`: the lines of a hand-written text (a notebook source, the README outside its generated
  blocks) that contain one of the given values, e.g. the paper's numbers (:mod:`.paper_numbers`) or the
  committed runs' headline results.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

# a number not glued to a word ("BLEU-4", "s0", "x_2", "1e-3" is read whole), with an optional percent sign
NUMBER = re.compile(r"(?<![\w.\-−])(\d{1,3}(?:,\d{3})+|\d+)(\.\d+)?(?:e[-+]?\d+)?(%?)(?![\w])")
STRUCTURAL = frozenset({"0", "1", "95%", "25%", "33.3%"})   # "excludes 0", "95% interval", the chance levels
COMPARISON = re.compile(r"(\d[\d,]*(?:\.\d+)?)%?\)?[^\d.;:]{0,40}?\b(is above|is below|is level with)\b"
                        r"[^\d;:]{0,40}?(\d[\d,]*(?:\.\d+)?)")
CHANGE = re.compile(r"\b(raises|lowers)\b[^;:]{0,60}?\bfrom (\d[\d,]*(?:\.\d+)?)%? to (\d[\d,]*(?:\.\d+)?)")


def record_values(*records: Any) -> list[float]:
    """Every finite number inside ``records`` (numbers, mappings, sequences, pandas objects), flattened."""
    out: list[float] = []

    def walk(x: Any) -> None:
        if isinstance(x, bool) or x is None or isinstance(x, str):
            return
        if isinstance(x, (int, float)):
            if math.isfinite(float(x)):
                out.append(float(x))
            return
        if hasattr(x, "to_numpy") and hasattr(x, "dtypes"):          # a DataFrame or Series
            for v in x.to_numpy().ravel().tolist():
                walk(v)
            if hasattr(x, "index"):
                walk(list(x.index))
            return
        if hasattr(x, "item") and hasattr(x, "dtype"):                 # a numpy scalar
            walk(x.item())
            return
        if isinstance(x, Mapping):
            for v in x.values():
                walk(v)
            return
        if isinstance(x, Iterable):
            for v in x:
                walk(v)

    for r in records:
        walk(r)
    return out


def numbers_in(text: str) -> list[str]:
    """The numbers a sentence states, as written ("93.7", "1,408", "94%")."""
    return [m.group(0) for m in NUMBER.finditer(text)]


def _matches(token: str, values: Sequence[float]) -> bool:
    percent = token.endswith("%")
    body = token.rstrip("%").replace(",", "")
    written = float(body)
    digits = len(body.split(".", 1)[1]) if "." in body and "e" not in body else 0
    tol = 0.5 * 10 ** -digits + 1e-9
    for v in values:
        candidates = (v, v * 100) if percent else (v,)
        if any(abs(c - written) <= tol for c in candidates):
            return True
    return False


def unsupported_numbers(text: str, *records: Any, derived: Iterable[float] = (),
                        structural: Iterable[str] = STRUCTURAL) -> list[str]:
    """The numbers of ``text`` that are none of the records' values (nor ``derived``, values the caller computed
    from them, such as a difference), at the precision written; [] when the sentence is fully supported."""
    values = record_values(*records) + [float(d) for d in derived]
    allowed = set(structural)
    return [t for t in numbers_in(text) if t not in allowed and not _matches(t, values)]


def wrong_comparisons(text: str) -> list[str]:
    """The comparisons of ``text`` that its own numbers contradict ("93.7 is above ... 97.1")."""
    bad = []
    for m in COMPARISON.finditer(text):
        a, word, b = float(m.group(1).replace(",", "")), m.group(2), float(m.group(3).replace(",", ""))
        ok = {"is above": a > b, "is below": a < b, "is level with": abs(a - b) <= 0.05 + 1e-9}[word]
        if not ok:
            bad.append(m.group(0))
    for m in CHANGE.finditer(text):
        word, a, b = m.group(1), float(m.group(2).replace(",", "")), float(m.group(3).replace(",", ""))
        if (word == "raises") != (b > a):
            bad.append(m.group(0))
    return bad


def typed_values(lines: Iterable[str], values: Iterable[str]) -> list[tuple[int, str, str]]:
    """(line number, value, line) for each line that contains one of ``values`` as a number of its own (not as
    part of a longer number: "96.6" is found in "CIDEr-D 96.6" but not in "196.61")."""
    patterns = [(v, re.compile(rf"(?<![\d.]){re.escape(v)}(?![\d])")) for v in values]
    return [(k, v, line) for k, line in enumerate(lines, 1) for v, pat in patterns if pat.search(line)]

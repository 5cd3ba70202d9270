"""Checks that a generated sentence says only what its record holds, and that no hand-written line types a
result or a paper value.

Every sentence about results (a notebook's takeaways, a README block, a table note) is filled from numbers by
code (:mod:`.takeaways`, :mod:`.readme_results`, :mod:`crt_core.jobs.job_timing`). These checks make that
testable:

- :func:`unsupported_numbers`: every number written in a sentence must be one of the record's values (or a
  value derived from them that the caller names), shown at the precision written: "93.7" matches 93.70079,
  "94%" matches a share of 0.9412 or a percentage of 94.1. Numbers that are part of a name ("BLEU-4",
  "(g)", "s0", "e-35" of a written exponent) are not numbers of the sentence.
- :func:`wrong_comparisons`: every "A is above / is below / is level with ... B", "raises / lifts ... from A to
  B" and "lowers / cuts ... from A to B" must agree with A and B as written.
- :func:`wrong_verdicts`: every verdict a text states must be the claims table's own (:mod:`crt_core.report.tables.claims`): the form
  :func:`crt_core.report.tables.claims.verdict_phrase` writes ("CRT (g) above (f) on CIDEr-D: not shown (ours -1.2, 95%
  CI [-4.4, +2.4])", the word and the numbers), a list "Not shown: A on M; B on M.", a row of a rendered claims
  table; and no verdict word outside :data:`crt_core.report.tables.claims.VERDICTS` ("does not hold", "not shown to
  differ").
- :func:`typed_values`: the lines of a hand-written text (a notebook source, the README outside its generated
  blocks) that contain one of the given values, e.g. the paper's numbers (:mod:`crt_core.report.tables.paper_numbers`) or the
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
RAISING = ("raises", "lifts")
CHANGE = re.compile(r"\b(raises|lowers|lifts|cuts)\b[^;:]{0,60}?\bfrom (\d[\d,]*(?:\.\d+)?)%? to (\d[\d,]*(?:\.\d+)?)")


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
        if (word in RAISING) != (b > a):
            bad.append(m.group(0))
    return bad


def typed_values(lines: Iterable[str], values: Iterable[str]) -> list[tuple[int, str, str]]:
    """(line number, value, line) for each line that contains one of ``values`` as a number of its own (not as
    part of a longer number: "96.6" is found in "CIDEr-D 96.6" but not in "196.61")."""
    patterns = [(v, re.compile(rf"(?<![\d.]){re.escape(v)}(?![\d])")) for v in values]
    return [(k, v, line) for k, line in enumerate(lines, 1) for v, pat in patterns if pat.search(line)]


# ---- verdicts: the claims table's own words ----------------------------------------------------------------------
OFF_VOCABULARY = re.compile(r"\b(does not hold|do not hold|doesn't hold|did not hold|fails to hold|"
                            r"not shown to differ(?: from)?|is shown to|was shown to)\b", re.I)
VERDICT_WORDS = r"holds|not shown|contradicted|no data|n/a"
VERDICT_LIST = re.compile(r"\b(Holds|Not shown|Contradicted): (\S)")
LIST_ITEM_END = re.compile(r"; |[.](?=\s|$)")
PHRASE_NUMBERS = re.compile(r"\A \(ours ([+\-−]?\d+\.\d), 95% CI \[([+\-−]?\d+\.\d), ([+\-−]?\d+\.\d)\]\)")


def _signed(text: str) -> float:
    return float(text.replace("−", "-"))


def wrong_verdicts(text: str, rows: Mapping[tuple[str, str], Any]) -> list[str]:
    """The verdict statements of ``text`` that differ from the claims rows ``rows`` ({(claim, metric): a
    :class:`crt_core.report.tables.claims.ClaimRow`}, e.g. :func:`crt_core.report.tables.claims_record.read_claims_markdown`),
    and every verdict word outside the claims vocabulary; [] when every verdict is the table's."""
    bad = [f"verdict word outside the claims vocabulary: {m.group(0)!r}" for m in OFF_VOCABULARY.finditer(text)]
    metrics = sorted({m for _, m in rows}, key=len, reverse=True)
    for claim in sorted({c for c, _ in rows}, key=len, reverse=True):
        form = re.compile(rf"(?<![\w(\[]){re.escape(claim)} on ({'|'.join(map(re.escape, metrics))}): "
                          rf"({VERDICT_WORDS})\b")
        for m in form.finditer(text):
            row = rows.get((claim, m.group(1)))
            if row is None:
                bad.append(f"no claims row {claim!r} on {m.group(1)}: {m.group(0)!r}")
                continue
            if m.group(2) != row.verdict:
                bad.append(f"{m.group(0)!r}: the claims table says {row.verdict!r}")
            got = PHRASE_NUMBERS.match(text[m.end():])
            if got and row.ours is not None and row.low is not None and row.high is not None:
                said = [_signed(g) for g in got.groups()]
                if any(abs(x - y) > 0.05 + 1e-9 for x, y in zip(said, (row.ours, row.low, row.high))):
                    bad.append(f"{m.group(0)}{got.group(0)}: the claims table has ours {row.ours:+.1f}, "
                               f"[{row.low:+.1f}, {row.high:+.1f}]")
    names = sorted(((f"{c} on {m}", r) for (c, m), r in rows.items()), key=lambda x: len(x[0]), reverse=True)
    for m in VERDICT_LIST.finditer(text):       # "Not shown: A on M (†); B on M." : each name is a known row
        word, pos = m.group(1).lower(), m.start(2)
        while True:
            found = next(((n, r) for n, r in names if text.startswith(n, pos)), None)
            if found is None:
                bad.append(f"{m.group(1)}: {LIST_ITEM_END.split(text[pos:], 1)[0]!r} is no claims row")
                break
            if found[1].verdict != word:
                bad.append(f"{m.group(1)}: {found[0]!r}: the claims table says {found[1].verdict!r}")
            pos += len(found[0])
            pos += len(re.match(r"(?: \(†\))?", text[pos:]).group(0))
            if not text.startswith("; ", pos):
                break
            pos += 2
    for line in text.splitlines():                  # a rendered claims table: | claim | ... | metric | ... | verdict |
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 8 and line.lstrip().startswith("|") and (cells[0], cells[2]) in rows:
            said = [c for c in cells if c in (*VERDICT_WORDS.split("|"),)]
            want = rows[(cells[0], cells[2])].verdict
            if said and said[0] != want:
                bad.append(f"table row {cells[0]!r} on {cells[2]}: {said[0]!r}, the claims table says {want!r}")
    return bad

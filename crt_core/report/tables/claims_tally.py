"""The claims table (:mod:`.claims`) counted for a reader: which rows test the paper's claims and which are this
repository's own, which of the paper's hold only trivially, and what a contradicted row's numbers say.

Read back from the table's cells (``claims.md`` is the record), never from the code that made them:

- a row is **the repository's own** when it tests something the paper does not have: a method of ours, alone or
  with the paper's thesis tested on it (the claim names "[ours]" or "listener reranking", :data:`OWN_MARKERS`).
  Every other row tests a claim of the paper on the paper's model: an ordering of its Tables II and III, its
  error analysis, its MOS, or its stated thesis (section I);
- an error-analysis claim "a outnumbers b" **holds trivially** when side b counts no error at all in the
  annotation sheet: one error of side a is then enough. The reason is said from the sheet (for SE: how many of
  the sampled outputs hold a spatial expression at all, :func:`crt_core.evaluation.diagnostics.has_spatial_expression`);
- a Tables II/III claim **compares with a blind side** when one side sees no target (:mod:`crt_core.report.blind_rows`): it
  shows that CRT beats one or a few sentences said for every object;
- a **contradicted** row is said with both margins: ours (with its interval) and the paper's own, with whether
  the paper's numbers separate the two sides at all (its Welch test, the row's evidence cell).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from crt_core.evaluation.diagnostics import has_spatial_expression
from crt_core.report.blind_rows import sees_target, side_name
from crt_core.report.tables.claims import CLAIMS_HEADER, ERROR_CLAIMS, NOT_SEPARATED, metric_claims, reversed_claim
from crt_core.report.tables.table_format import Cell, Table

OWN_MARKERS = ("[ours]", "listener reranking")
NUMBER = re.compile(r"[-+−]?\d+(?:\.\d+)?")
CATEGORY_WORDS = {"STE": "serious target", "MTE": "minor target", "DE": "destination", "SE": "spatial-expression",
                  "O": "other"}


@dataclass
class ClaimLine:
    """One row of a claims table, read back from its cells."""

    claim: str
    metric: str
    verdict: str
    group: str = ""
    paper: float | None = None
    ours: float | None = None
    low: float | None = None
    high: float | None = None
    evidence: str = ""

    @property
    def name(self) -> str:
        return f"{self.claim} on {self.metric}"


def _number(text: str) -> float | None:
    m = NUMBER.search(text or "")
    return float(m.group(0).replace("−", "-")) if m else None


def claim_lines(table: Table) -> list[ClaimLine]:
    """The rows of a claims :class:`Table` (columns it lacks are left empty)."""
    col = {h: i for i, h in enumerate(table.header)}

    def text(row: list, header: str) -> str:
        return row[col[header]].text if header in col else ""

    out = []
    for row in table.rows:
        ci = [float(v.replace("−", "-")) for v in NUMBER.findall(text(row, CLAIMS_HEADER[6]))]
        out.append(ClaimLine(text(row, "claim"), text(row, "metric"), text(row, "verdict"),
                             group=text(row, CLAIMS_HEADER[1]), paper=_number(text(row, CLAIMS_HEADER[3])),
                             ours=_number(text(row, CLAIMS_HEADER[5])), low=ci[0] if len(ci) == 2 else None,
                             high=ci[1] if len(ci) == 2 else None, evidence=text(row, CLAIMS_HEADER[4])))
    return out


def is_own(line: ClaimLine) -> bool:
    """Does the row test this repository's own method (:data:`OWN_MARKERS`), not a claim of the paper?"""
    return any(marker in line.claim for marker in OWN_MARKERS)


def _claim_sides() -> dict[str, tuple[tuple[str, str], tuple[str, str]]]:
    """{claim text: (side a, side b)} of the Tables II/III claims, in both directions (a row may be reversed)."""
    out = {}
    for a, b, text, _ in metric_claims():
        out[text] = (a, b)
        out[reversed_claim(text)] = (b, a)
    return out


def blind_comparisons(lines: list[ClaimLine]) -> tuple[list[ClaimLine], list[str]]:
    """The Tables II/III rows of ``lines`` one of whose sides sees no target (:func:`crt_core.report.blind_rows.sees_target`),
    and the names of those sides ("SAT", "CRT (a)"), in the order met."""
    sides = _claim_sides()
    rows, names = [], []
    for ln in lines:
        blind = [s for s in sides.get(ln.claim, ()) if not sees_target(*s)]
        if blind:
            rows.append(ln)
            names += [n for n in (side_name(*s) for s in blind) if n not in names]
    return rows, names


def _sheet_counts(sheet_csv: Path | None) -> tuple[dict[str, int], int, int] | None:
    """({category: errors}, sampled outputs, outputs with a spatial expression) of an annotation sheet whose
    category columns are filled; None without one."""
    if sheet_csv is None or not Path(sheet_csv).is_file():
        return None
    sheet = pd.read_csv(sheet_csv, keep_default_na=False)
    cats = {c for _, a, b in ERROR_CLAIMS for c in (*a, *b)}
    if not cats <= set(sheet.columns) or "generated" not in sheet.columns:
        raise ValueError(f"{sheet_csv}: an annotation sheet needs the columns generated, {', '.join(sorted(cats))}")
    values = {c: pd.to_numeric(sheet[c], errors="coerce") for c in cats}
    if any(v.isna().any() for v in values.values()):
        return None                                       # not fully labelled: the claims say "no data"
    spatial = sum(has_spatial_expression(str(s)) for s in sheet["generated"])
    return {c: int(v.sum()) for c, v in values.items()}, len(sheet), spatial


def trivial_claims(lines: list[ClaimLine], sheet_csv: Path | None) -> list[tuple[ClaimLine, str]]:
    """(row, why) for each error-analysis claim that holds while its side b counts no error in the sheet."""
    counts = _sheet_counts(sheet_csv)
    if counts is None:
        return []
    errors, n, spatial = counts
    by_claim = {claim: (a, b) for claim, a, b in ERROR_CLAIMS}
    out = []
    for ln in lines:
        a, b = by_claim.get(ln.claim, ((), None))
        if ln.verdict != "holds" or b is None or sum(errors[c] for c in b) != 0:
            continue
        why = f"{' + '.join(b)} is 0 in all {n} sampled outputs"
        if "SE" in b:
            why += (", because none of them holds a spatial expression at all" if spatial == 0 else
                    f" ({spatial} of them {'holds' if spatial == 1 else 'hold'} a spatial expression at all)")
        side_a = "target" if set(a) == {"STE", "MTE"} else " or ".join(CATEGORY_WORDS[c] for c in a)
        out.append((ln, why + f", so one {side_a} error is enough"))
    return out


def _p_value(evidence: str) -> str | None:
    m = re.search(r"p = ([0-9.e\-+]+)", evidence)
    return m.group(1) if m else None


def contradicted_text(line: ClaimLine, name: str | None = None) -> str:
    """"ABEN above CRT on BLEU4: here CRT is ahead of ABEN by 10.3 (95% CI 9.3 to 11.3); the paper's ABEN lead
    of +0.3 is inside its own spread (its numbers do not separate the two: Welch p = 0.64)"; ``name`` replaces
    the row's name at the start (e.g. with a mark)."""
    name = line.name if name is None else name
    a, sep, b = line.claim.partition(" above ")
    if not sep or line.ours is None:
        return name
    text = f"{name}: here {b} is ahead of {a} by {abs(line.ours):.1f}"
    if line.low is not None and line.high is not None:
        lo, hi = sorted((abs(line.low), abs(line.high)))
        text += f" (95% CI {lo:.1f} to {hi:.1f})"
    if line.paper is not None:
        p = _p_value(line.evidence)
        where = (f"inside its own spread (its numbers do not separate the two: Welch p = {p})"
                 if line.evidence.startswith(NOT_SEPARATED) else
                 f"separated by its own numbers (Welch p = {p})" if p else "")
        text += f"; the paper's {a} lead of {line.paper:+.1f}" + (f" is {where}" if where else "")
    return text


def claims_table_from_markdown(path: str | Path) -> Table:
    """A claims :class:`Table` read back from its written ``claims.md`` (header, cells with their bold marks, the
    provenance footer's fields), so that the README's paragraph can be rendered from the committed record.
    ValueError naming the file when it holds no claims table."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    rows = [ln for ln in lines if ln.startswith("| ")]
    if not rows or "verdict" not in rows[0]:
        raise ValueError(f"{path}: no claims table (a Markdown table with a verdict column)")
    split = (lambda ln: [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\) \| ", ln.strip()[2:-2])])
    header = split(rows[0])
    cells = []
    for k, ln in enumerate(rows[1:], 2):
        texts = split(ln)
        if len(texts) != len(header):
            raise ValueError(f"{path}: table row {k} has {len(texts)} cells, the header {len(header)}")
        cells.append([Cell(t[2:-2], bold=True) if t.startswith("**") and t.endswith("**") else Cell(t)
                      for t in texts])
    prov = {}
    if "**Provenance.**" in lines:
        for ln in lines[lines.index("**Provenance.**") + 1:]:
            key, sep, value = ln[2:].partition(": ")
            if ln.startswith("- ") and sep:
                prov[key] = value
    return Table("claims", lines[0].lstrip("# "), header, cells, [], prov)

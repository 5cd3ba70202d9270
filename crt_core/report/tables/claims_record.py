"""The claims rows read back, so that every verdict a takeaway or the README states is the claims table's own.

:func:`rows_from_table` reads a claims :class:`~.table_format.Table` (:func:`crt_core.report.tables.claims.table_claims`,
what notebook 04 builds), :func:`read_claims_markdown` the committed ``paper_tables/<profile>/claims.md``; both
give {(claim, metric): :class:`~crt_core.report.tables.claims.ClaimRow`} with the verdict, ours a − b and its 95%
interval. :func:`claim_row` looks one up and names what is missing when it is not there.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path

from crt_core.report.tables.claims import CLAIMS_HEADER, ClaimRow
from crt_core.report.tables.table_format import Table

ClaimRows = dict[tuple[str, str], ClaimRow]
_COLUMNS = {"claim": CLAIMS_HEADER[0], "group": CLAIMS_HEADER[1], "metric": CLAIMS_HEADER[2],
            "paper": CLAIMS_HEADER[3], "ours": CLAIMS_HEADER[5], "ci": CLAIMS_HEADER[6], "verdict": CLAIMS_HEADER[7],
            "detail": CLAIMS_HEADER[8]}
_CI = re.compile(r"^\[([+\-−]?\d+(?:\.\d+)?), ([+\-−]?\d+(?:\.\d+)?)\]$")


def _number(text: str) -> float | None:
    text = text.strip().replace("−", "-")
    try:
        return float(text)
    except ValueError:
        return None


def _row(cells: Mapping[str, str], where: str) -> ClaimRow:
    ci = _CI.match(cells["ci"].strip())
    if cells["ci"].strip() not in ("", "—") and ci is None:
        raise ValueError(f"{where}: column {_COLUMNS['ci']!r} reads {cells['ci']!r}, not '[low, high]' or '—'")
    return ClaimRow(cells["claim"], cells["group"], cells["metric"], _number(cells["paper"]),
                    ours=_number(cells["ours"]), low=_number(ci.group(1)) if ci else None,
                    high=_number(ci.group(2)) if ci else None, verdict=cells["verdict"].strip().strip("*"),
                    detail=cells["detail"])


def _rows(header: Sequence[str], body: Sequence[Sequence[str]], where: str) -> ClaimRows:
    missing = [c for c in _COLUMNS.values() if c not in header]
    if missing:
        raise ValueError(f"{where}: not a claims table, no column(s) {', '.join(map(repr, missing))}")
    col = {k: header.index(h) for k, h in _COLUMNS.items()}
    out: ClaimRows = {}
    for k, cells in enumerate(body, 1):
        if len(cells) != len(header):
            raise ValueError(f"{where}: row {k} has {len(cells)} cells, the header {len(header)}")
        row = _row({key: cells[i] for key, i in col.items()}, f"{where}, row {k}")
        out[(row.claim, row.metric)] = row
    return out


def rows_from_table(table: Table) -> ClaimRows:
    """{(claim, metric): ClaimRow} of a claims :class:`Table`."""
    return _rows(list(table.header), [[c.text for c in row] for row in table.rows], f"table {table.key!r}")


def read_claims_markdown(path: str | Path) -> ClaimRows:
    """{(claim, metric): ClaimRow} of a written ``claims.md`` (:func:`crt_core.report.tables.tables.write_all_tables`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no claims table at {path}")
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.startswith("|")]
    if len(lines) < 2:
        raise ValueError(f"{path}: no Markdown table in it")
    split = (lambda ln: [c.strip() for c in ln.strip().strip("|").split(" | ")])
    return _rows(split(lines[0]), [split(ln) for ln in lines[2:]], str(path))


def claim_row(rows: Mapping[tuple[str, str], ClaimRow], claim: str, metric: str) -> ClaimRow | None:
    """The row of ``claim`` on ``metric``, or None when the table has none (a run missing, another profile)."""
    return rows.get((claim, metric))

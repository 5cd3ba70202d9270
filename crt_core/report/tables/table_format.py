"""Cells and tables as data, and their two renderings: Markdown (for the README and notebooks) and LaTeX
(for papers). A number is a :class:`Cell` with its mean ± std text; a table ends with its provenance footer.
"""
from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from crt_core.report.tables.provenance import JOB_PROVENANCE_KEYS, PROVENANCE_KEYS, STUDY_PROVENANCE_KEYS, spice_line

NOT_GIVEN = "—"        # the paper's value is not given here
MISSING = "missing"    # no finished run
CHECK = "✓"

# ------------------------------------------------------------------------------------------------- cells, tables
@dataclass
class Cell:
    text: str
    bold: bool = False
    value: float | None = None        # what bolding compares; None for words


@dataclass
class Table:
    """A rendered table: a title, a header, rows of cells, notes and the provenance footer."""

    key: str
    title: str
    header: list[str]
    rows: list[list[Cell]]
    notes: list[str] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)

    def frame(self) -> pd.DataFrame:
        """The cells' texts as a DataFrame (for display in notebooks)."""
        return pd.DataFrame([[c.text for c in row] for row in self.rows], columns=self.header)


def is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


def mean_std_text(mean: Any, std: Any, digits: int = 1) -> str:
    """"12.3 ± 0.4"; "12.3 (n=1)" when one seed leaves no std; "missing" for no value."""
    if not is_number(mean):
        return MISSING
    if not is_number(std):
        return f"{float(mean):.{digits}f} (n=1)"
    return f"{float(mean):.{digits}f} ± {float(std):.{digits}f}"


def number_cell(mean: Any, std: Any, digits: int = 1) -> Cell:
    return Cell(mean_std_text(mean, std, digits), value=float(mean) if is_number(mean) else None)


def paper_cell(pair: tuple[float, float] | None) -> Cell:
    if pair is None:
        return Cell(NOT_GIVEN)
    return Cell(f"{pair[0]:.1f} ± {pair[1]:.1f}", value=pair[0])


def bold_best(rows: list[list[Cell]], columns: Sequence[int], row_groups: Sequence[Sequence[int]],
              higher_is_better: bool = True) -> None:
    """Bold the best value of each column within each group of rows, compared as shown (one decimal): ties
    are all bold, but when every value ties there is no best and nothing is bold. Words are skipped."""
    for col in columns:
        for group in row_groups:
            vals = [(r, rows[r][col].value) for r in group if rows[r][col].value is not None]
            if not vals or (len(vals) > 1 and len({round(v, 1) for _, v in vals}) == 1):
                continue
            best = max(v for _, v in vals) if higher_is_better else min(v for _, v in vals)
            for r, v in vals:
                if round(v, 1) == round(best, 1):
                    rows[r][col].bold = True


def short_spice_reason(reason: str) -> str:
    """A few words for a table cell; the full reason goes in a note."""
    text = reason.lower()
    if "corenlp" in text or "jar" in text:
        return "CoreNLP jars missing"
    if "java" in text and "path" in text:
        return "no Java"
    return textwrap.shorten(reason, width=40, placeholder=" …")     # at a word boundary


# ------------------------------------------------------------------------------------------------ rendering
def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def provenance_lines(prov: dict[str, Any]) -> list[tuple[str, str]]:
    """(key, text) pairs in :data:`PROVENANCE_KEYS` order (:data:`STUDY_PROVENANCE_KEYS` for a human study's
    footer, which has a "study" field; :data:`JOB_PROVENANCE_KEYS` for a job's, which has a "job" field)."""
    out = []
    keys = STUDY_PROVENANCE_KEYS if "study" in prov else JOB_PROVENANCE_KEYS if "job" in prov else PROVENANCE_KEYS
    for key in keys:
        value = prov.get(key, MISSING)
        if key == "SPICE":
            text = spice_line(prov)
        elif isinstance(value, list):
            text = ", ".join(str(v) for v in value) if value else "none"
        else:
            text = str(value)
        out.append((key, text))
    return out


def to_markdown(table: Table, footer: bool = True) -> str:
    """The table in Markdown; ``footer=False`` leaves out the provenance (for a table followed by others that
    share one footer)."""
    lines = [f"### {table.title}", "", "| " + " | ".join(_md_escape(h) for h in table.header) + " |",
             "|" + "|".join("---" for _ in table.header) + "|"]
    for row in table.rows:
        cells = [f"**{_md_escape(c.text)}**" if c.bold else _md_escape(c.text) for c in row]
        lines.append("| " + " | ".join(cells) + " |")
    if table.notes:
        lines += ["", "Notes:"] + [f"{k}. {n}" for k, n in enumerate(table.notes, 1)]
    if footer:
        lines += ["", "**Provenance.**"] + [f"- {k}: {v}" for k, v in provenance_lines(table.provenance)]
    return "\n".join(lines) + "\n"


LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                 "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                 "±": r"$\pm$", "—": "---", "…": r"\ldots{}", "β": r"$\beta$", "✓": r"$\checkmark$",
                 "×": r"$\times$", "−": r"$-$", "≤": r"$\le$", "·": r"$\cdot$", "ω": r"$\omega$"}


def latex_escape(text: str) -> str:
    return "".join(LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def to_latex(table: Table) -> str:
    """A ``table`` float with a ``tabular`` (needs ``amssymb`` for the check marks)."""
    spec = "l" * len(table.header)
    lines = [f"% {table.key}: generated by crt_core.report.tables; needs \\usepackage{{amssymb}}",
             r"\begin{table}[t]", r"\centering", r"\scriptsize",
             f"\\caption{{{latex_escape(table.title)}}}", f"\\label{{tab:{table.key.replace('_', '-')}}}",
             f"\\begin{{tabular}}{{{spec}}}", r"\hline",
             " & ".join(latex_escape(h) for h in table.header) + r" \\", r"\hline"]
    for row in table.rows:
        cells = [f"\\textbf{{{latex_escape(c.text)}}}" if c.bold else latex_escape(c.text) for c in row]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\hline", r"\end{tabular}", "", r"\raggedright"]
    for k, note in enumerate(table.notes, 1):
        lines.append(f"\\par {k}. {latex_escape(note)}")
    lines.append(r"\par \textbf{Provenance.} " + "; ".join(f"{latex_escape(k)}: {latex_escape(v)}"
                                                           for k, v in provenance_lines(table.provenance)))
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def readable_series(values: Any, keys: Sequence[str], digits: int = 3) -> Any:
    """A pandas Series of ``values[key]`` for ``keys`` as a notebook shows it: whole numbers stay whole (no
    "40.000000" when one value of the column is a float), other floats are rounded to ``digits``."""
    def shown(v: Any) -> Any:
        if isinstance(v, float) and v.is_integer():
            return int(v)
        return round(v, digits) if isinstance(v, float) else v

    return pd.Series({k: shown(values[k]) for k in keys}, dtype=object)

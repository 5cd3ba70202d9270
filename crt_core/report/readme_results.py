"""The README's results paragraph, generated from the claims table (:mod:`.claims`), never written by hand.

:func:`results_paragraph` renders how many of the paper's claims hold, are not shown or are contradicted on
the default profile, naming each one that does not hold; :func:`update_readme` rewrites the text between the
markers ``<!-- results:begin -->`` and ``<!-- results:end -->`` of ``README.md`` with it.
"""
from __future__ import annotations

from pathlib import Path

from crt_core.experiments.results import aggregate, format_mean_std, load_results
from crt_core.report.blind_rows import blind_label, blind_note, distinct_text
from crt_core.report.claims import PAPER_ALPHA, not_separated_in_paper, verdict_counts
from crt_core.report.paper_numbers import PAPER_RUNS
from crt_core.report.table_format import Table
from crt_core.report.tables_methods import METHOD_NAMES, METHOD_ORDER, load_calibration_rows

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"


def results_paragraph(claims: Table, table_path: str = "paper_tables/default/claims.md") -> str:
    """A short Markdown paragraph from a claims :class:`Table` (its verdict, claim and metric cells)."""
    by = verdict_counts(claims)
    tested = sum(len(by[v]) for v in ("holds", "not shown", "contradicted"))
    prov = claims.provenance
    are = (lambda n: f"{n} holds" if n == 1 else f"{n} hold")
    lines = [f"Of {tested} tested claims (the paper's orderings and its stated goal of unambiguous instructions; "
             f"`{table_path}`: paired bootstrap over test images, all seeds, 95% interval; profile "
             f"{prov.get('profile', '?')}, commit {prov.get('commit', '?')}), **{are(len(by['holds']))}**, "
             f"**{len(by['not shown'])} {'is' if len(by['not shown']) == 1 else 'are'} not shown** and "
             f"**{len(by['contradicted'])} {'is' if len(by['contradicted']) == 1 else 'are'} contradicted**."]
    unseparated = not_separated_in_paper(claims)
    mark = (lambda name: f"{name} (†)" if name in unseparated else name)
    for verdict, word in (("contradicted", "Contradicted"), ("not shown", "Not shown")):
        if by[verdict]:
            lines.append(f"{word}: {'; '.join(map(mark, by[verdict]))}.")
    marked = [n for v in ("contradicted", "not shown") for n in by[v] if n in unseparated]
    if marked:
        lines.append(f"(†) {len(marked)} of these the paper's own numbers do not separate either (Welch's t on its "
                     f"mean ± std over {PAPER_RUNS} runs, p ≥ {PAPER_ALPHA:g}; crt_core.evaluation.welch).")
    untested = by.get("no data", []) + by.get("n/a", [])
    if untested:
        lines.append(f"Not testable here ({len(untested)}): {'; '.join(untested)}.")
    return " ".join(lines)


SUMMARY_METRICS = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "dest_accuracy", "unique_id_share")
SUMMARY_NAMES = {"dest_accuracy": "destination accuracy", "unique_id_share": "unique id. (look-alikes)"}


def methods_summary(results_dir: str | Path, profile: str, calibration_file: str | Path | None = None) -> str:
    """A Markdown table of Table II's methods on the profile's finished runs (condition g, object unit, ×100,
    mean ± std over seeds) with each method's distinct sentences; the rows that see no target marked
    (:mod:`.blind_rows`) and the constant-sentence calibration row under them (``calibration_file``, default
    ``<results_dir>/../calibration/<profile>.json``); the references' unique-identification share; "" without
    runs."""
    df = load_results(results_dir, profile)
    if not len(df):
        return ""
    df = df[df["condition"] == "g"]
    metrics = tuple(m for m in SUMMARY_METRICS if m in df.columns)
    table = format_mean_std(aggregate(df, metrics, by=("method",)), metrics)
    header = ["method", *(SUMMARY_NAMES.get(m, m) for m in metrics), "distinct sentences", "seeds"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for method in METHOD_ORDER:
        if method in table.index:
            row = table.loc[method]
            distinct = distinct_text(df, method, "g", short=True) or "not recorded"
            lines.append("| " + " | ".join([blind_label(METHOD_NAMES[method], method, "g"),
                                            *(str(row[m]) for m in metrics), distinct, str(row["seeds"])]) + " |")
    if calibration_file is None:
        calibration_file = Path(results_dir).parent / "calibration" / f"{profile}.json"
    calibration = load_calibration_rows(Path(calibration_file))
    constant = calibration.get("constant sentence") if isinstance(calibration, dict) else None
    if constant:
        lines.append("| " + " | ".join(["[calibration] constant sentence",
                                        *(f"{constant[m]:.1f}" if m in constant else "—" for m in metrics),
                                        "1 (by design)", "—"]) + " |")
    note = blind_note(df, calibration)
    if note:
        lines.append("")
        lines.append(note)
    if "unique_id_reference_share" in df.columns and df["unique_id_reference_share"].notna().any():
        lines.append("")
        lines.append(f"The test references themselves identify {df['unique_id_reference_share'].mean():.1f}% of "
                     f"the look-alike targets uniquely.")
    return "\n".join(lines)


def update_readme(readme: str | Path, paragraph: str, begin: str = BEGIN, end: str = END) -> bool:
    """Replace the text between the markers ``begin`` and ``end`` (default :data:`BEGIN`, :data:`END`) in
    ``readme`` with ``paragraph``; True when the file changed. ValueError naming the file when the markers are
    missing or out of order."""
    readme = Path(readme)
    text = readme.read_text(encoding="utf-8")
    start, stop = text.find(begin), text.find(end)
    if start < 0 or stop < 0 or stop < start:
        raise ValueError(f"{readme}: needs the markers {begin} and {end} (in this order) around the generated "
                         "paragraph")
    new = text[:start + len(begin)] + "\n" + paragraph.strip() + "\n" + text[stop:]
    if new == text:
        return False
    tmp = readme.with_name(readme.name + ".tmp")
    tmp.write_text(new, encoding="utf-8")
    tmp.replace(readme)
    return True


def readme_block(readme: str | Path, begin: str = BEGIN, end: str = END) -> str:
    """The text now between the markers (stripped), for checking that it matches what generated it."""
    text = Path(readme).read_text(encoding="utf-8")
    start, stop = text.find(begin), text.find(end)
    if start < 0 or stop < start:
        raise ValueError(f"{readme}: no {begin} ... {end} block")
    return text[start + len(begin):stop].strip()

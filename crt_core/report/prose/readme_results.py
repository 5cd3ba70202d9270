"""The README's results paragraph, generated from the claims table (:mod:`crt_core.report.tables.claims`), never written by hand.

:func:`results_paragraph` renders how many rows test the paper's claims and how many are this repository's own,
and how many of the paper's hold, are not shown or are contradicted on the default profile, naming each one that
does not hold and each that holds only trivially (:mod:`crt_core.report.tables.claims_tally`); :func:`update_readme` rewrites the text between the
markers ``<!-- results:begin -->`` and ``<!-- results:end -->`` of ``README.md`` with it.
"""
from __future__ import annotations

from pathlib import Path

from crt_core.experiments.results import aggregate, format_mean_std, load_results
from crt_core.report.blind_rows import blind_label, blind_note, distinct_text
from crt_core.report.tables.claims import PAPER_ALPHA, VERDICTS, not_separated_in_paper
from crt_core.report.tables.claims_tally import (blind_comparisons, claim_lines, contradicted_text, is_own,
                                                 trivial_claims)
from crt_core.report.tables.paper_numbers import PAPER_RUNS
from crt_core.report.tables.table_format import Table
from crt_core.report.tables.tables_methods import METHOD_NAMES, METHOD_ORDER, load_calibration_rows

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"


def results_paragraph(claims: Table, table_path: str = "paper_tables/default/claims.md",
                      sheet_csv: str | Path | None = None) -> str:
    """A short Markdown paragraph from a claims :class:`Table`: how many rows test the paper's claims and how many
    are this repository's own (:func:`crt_core.report.tables.claims_tally.is_own`); of the paper's, how many hold, are not shown or are
    contradicted, naming each one that does not hold (a contradicted one with both margins), the ones that hold
    only trivially (from the annotation sheet ``sheet_csv``) and the ones that compare with a side that sees no
    target; then the repository's own rows with their verdicts."""
    lines = claim_lines(claims)
    tested = [ln for ln in lines if ln.verdict in VERDICTS]
    paper = [ln for ln in tested if not is_own(ln)]
    own = [ln for ln in tested if is_own(ln)]
    by = {v: [ln for ln in paper if ln.verdict == v] for v in VERDICTS}
    prov = claims.provenance
    are = (lambda n, word: f"{n} {word}" if n == 1 else f"{n} {'hold' if word == 'holds' else 'are ' + word}")
    be = (lambda n: "is" if n == 1 else "are")
    out = [f"The claims table (`{table_path}`: paired bootstrap over test images, all seeds, 95% interval; profile "
           f"{prov.get('profile', '?')}, commit {prov.get('commit', '?')}) tests {len(tested)} rows: {len(paper)} of "
           f"the paper's claims (the orderings of its Tables II and III, its error analysis and its stated aims)"
           + (f" and {len(own)} of this repository's own, which test this repository's methods, not the paper's model ("
              f"{'; '.join(ln.name for ln in own)})" if own else "") + "."]
    out.append(f"Of the paper's {len(paper)}, **{are(len(by['holds']), 'holds')}**, "
               f"**{len(by['not shown'])} {be(len(by['not shown']))} not shown** and "
               f"**{len(by['contradicted'])} {be(len(by['contradicted']))} contradicted**.")
    unseparated = not_separated_in_paper(claims)
    mark = (lambda name: f"{name} (†)" if name in unseparated else name)
    if by["contradicted"]:
        out.append(f"Contradicted: {'; '.join(contradicted_text(ln, mark(ln.name)) for ln in by['contradicted'])}.")
    if by["not shown"]:
        out.append(f"Not shown: {'; '.join(mark(ln.name) for ln in by['not shown'])}.")
    marked = [ln for v in ("contradicted", "not shown") for ln in by[v] if ln.name in unseparated]
    if marked:
        out.append(f"(†) {len(marked)} of these the paper's own numbers do not separate either (Welch's t on its "
                   f"mean ± std over {PAPER_RUNS} runs, p ≥ {PAPER_ALPHA:g}; crt_core.evaluation.welch).")
    trivial = trivial_claims(by["holds"], Path(sheet_csv) if sheet_csv else None)
    if trivial:
        out.append(f"{are(len(trivial), 'holds')} only trivially: "
                   + "; ".join(f"{ln.claim} ({why})" for ln, why in trivial) + ".")
    blind, blind_names = blind_comparisons(by["holds"])
    if blind:
        out.append(f"{len(blind)} of those that hold {'compares' if len(blind) == 1 else 'compare'} with a side that sees no target "
                   f"({', '.join(blind_names)}; crt_core.report.blind_rows), which writes one or a few sentences "
                   f"for every test object.")
    if own:
        out.append("This repository's own rows: " + "; ".join(f"{ln.name} {ln.verdict}" for ln in own) + ".")
    untested = [ln.name for ln in lines if ln.verdict not in VERDICTS]
    if untested:
        out.append(f"Not testable here ({len(untested)}): {'; '.join(untested)}.")
    return " ".join(out)


SUMMARY_METRICS = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "dest_accuracy", "unique_id_share")
SUMMARY_NAMES = {"dest_accuracy": "destination accuracy", "unique_id_share": "unique id. (look-alikes)"}


def methods_summary(results_dir: str | Path, profile: str, calibration_file: str | Path | None = None) -> str:
    """A Markdown table of Table II's methods on the profile's finished runs (condition g, object unit, ×100,
    mean ± std over seeds) with each method's distinct sentences; the rows that see no target marked
    (:mod:`crt_core.report.blind_rows`) and the constant-sentence calibration row under them (``calibration_file``, default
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


RESULTS_INTRO = ("Test split, one sentence per test object against all its instructions (object unit), ×100, "
                 "mean ± std over seeds (SPICE n/a: CoreNLP jars absent; checkpoints selected on CIDEr-D):")


def results_block(results_dir: str | Path, profile: str, claims: Table, sheet_csv: str | Path | None = None,
                  table_path: str | None = None) -> str:
    """The README's whole results block: :data:`RESULTS_INTRO`, :func:`methods_summary` of the runs and
    :func:`results_paragraph` of the claims table (``sheet_csv``: the annotation sheet its error claims read)."""
    summary = methods_summary(results_dir, profile)
    paragraph = results_paragraph(claims, table_path or f"paper_tables/{profile}/claims.md", sheet_csv=sheet_csv)
    return f"{RESULTS_INTRO}\n\n{summary}\n\n{paragraph}" if summary else paragraph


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

"""Notebook 04's generated sentences about the ablations (a)-(g): the best condition, what the claims table says
of the paper's orderings (its verdicts, never a verdict made from the means), the conditions with no target
stream, destination accuracy without x_dest against chance, and the exercise's context-removal change.

Every verdict comes from a claims row (:mod:`crt_core.report.tables.claims`, read back by
:mod:`crt_core.report.tables.claims_record`) in the one form :func:`~crt_core.report.tables.claims.verdict_phrase` writes; the
numbers come from the aggregated runs.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.report.tables.claims import verdict_phrase
from crt_core.report.tables.claims_record import ClaimRows, rows_from_table
from crt_core.report.tables.table_format import Table
from crt_core.report.prose.takeaways import Takeaways, blind_sentences

CHANCE_FOUR, CHANCE_THREE = 25.0, 100 / 3      # one bin of four; one of the three that are not the source bin
# the groups of the paper's Table III orderings, as metric_claims names them
TABLE_III_GROUPS = ("all streams best (Table III)", "destination helps", "context helps")


def _num(x: Any, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.{digits}f}"


def _mean(agg: Any, condition: str, column: str) -> float:
    rows = agg[agg["condition"] == condition]
    col = f"{column} mean"
    if not len(rows) or col not in rows or rows[col].iloc[0] is None:
        return float("nan")
    return float(rows[col].iloc[0])


def claims_of(claims: Table | Mapping[tuple[str, str], Any] | None) -> ClaimRows:
    """{(claim, metric): ClaimRow} of a claims Table or an already-read mapping; {} for None."""
    if claims is None:
        return {}
    return rows_from_table(claims) if isinstance(claims, Table) else dict(claims)


def table_iii_verdicts(claims: Table | Mapping[tuple[str, str], Any] | None, metric: str) -> list[str]:
    """One sentence per group of Table III's orderings on ``metric``: each claims row's verdict with ours and its
    interval (:func:`~crt_core.report.tables.claims.verdict_phrase`); [] when the table has none of them."""
    rows = [r for (_, m), r in claims_of(claims).items() if m == metric]
    out = []
    for group in TABLE_III_GROUPS:
        mine = [r for r in rows if r.group.split("; ")[0] == group]        # each row under its first group
        if mine:
            out.append(f"The paper's '{group}' on {metric}, tested over images and seeds (claims table): "
                       + "; ".join(map(verdict_phrase, mine)) + ".")
    return out


def _relation_to_chance(value: float) -> str:
    """"above" / "below" / "between" the two chance levels (a point of slack either side)."""
    return "above" if value > CHANCE_THREE + 1 else ("below" if value < CHANCE_FOUR - 1 else "between")


def _chance_words(value: float) -> str:
    rel = _relation_to_chance(value)
    return (f"which is {rel} chance (25% over four bins, 33.3% over the three bins other than the source)"
            if rel != "between" else "which is between the chance levels (25% over four bins, 33.3% over three)")


def destination_sentences(runs: Any, streams: Mapping[str, Sequence[str]]) -> tuple[list[str], dict[str, float]]:
    """Destination accuracy with and without x_dest, from the per-run rows (``dest_accuracy``, and
    ``dest_coverage``: the share of sentences that name a bin at all). Without x_dest a sentence can only guess;
    one that names no bin scores 0, so the mean is split into how often a bin is named and how often a named bin
    is the requested one. Returns the sentences and the numbers they state."""
    if runs is None or not len(runs) or "dest_accuracy" not in runs:
        return [], {}
    has = runs["condition"].map(lambda c: "destination" in streams.get(c, ()))
    with_d, without = runs[has & runs["dest_accuracy"].notna()], runs[~has & runs["dest_accuracy"].notna()]
    if not len(with_d) or not len(without):
        return [], {}
    mw, mo = float(with_d["dest_accuracy"].mean()), float(without["dest_accuracy"].mean())
    conds = [f"({c})" for c in sorted(set(without["condition"]))]
    conds_text = conds[0] if len(conds) == 1 else ", ".join(conds[:-1]) + " and " + conds[-1]
    out = [f"Conditions with x_dest name the requested bin in {_num(mw)}% of sentences on average; those without "
           f"it, {conds_text}, cannot know the destination and reach {_num(mo)}%, {_chance_words(mo)}."]
    numbers = {"with": mw, "without": mo}
    if "dest_coverage" in without and without["dest_coverage"].notna().all():
        cov = float(without["dest_coverage"].mean())
        silent = int((without["dest_coverage"] == 0).sum())
        named = float(without["dest_accuracy"].sum() / without["dest_coverage"].sum() * 100) \
            if without["dest_coverage"].sum() > 0 else float("nan")
        numbers.update(coverage=cov, named=named, silent=silent, runs=len(without))
        out.append(f"Without x_dest a sentence can only guess the bin, and one that names no bin scores 0: their "
                   f"sentences name a bin in {_num(cov)}% of cases ({silent} of the {len(without)} runs name none "
                   f"at all), and of the sentences that name one, {_num(named)}% name the requested bin, "
                   f"{_chance_words(named)}." if math.isfinite(named) else
                   f"Without x_dest none of the {len(without)} runs' sentences names a bin, so they all score 0.")
    return out, numbers


def ablation_takeaways(agg: Any, streams: Mapping[str, Sequence[str]], metric: str = "CIDEr-D", runs: Any = None,
                       claims: Table | Mapping[tuple[str, str], Any] | None = None) -> Takeaways:
    """Notebook 04's closing sentences: the best condition on ``metric`` (means over seeds), the claims table's
    verdict on each of Table III's orderings (``claims``: the claims Table or its rows; without it no verdict is
    said, only the means), the conditions with no target stream (``runs``: the per-run rows) and destination
    accuracy against chance (:func:`destination_sentences`)."""
    conds = list(agg["condition"])
    scores = {c: _mean(agg, c, metric) for c in conds}
    finite = {c: v for c, v in scores.items() if math.isfinite(v)}
    out = []
    if finite:
        best = max(finite, key=finite.get)
        out.append(f"On {metric}, the best condition is ({best}) with {_num(finite[best])}"
                   + (f"; the full model (g) has {_num(finite['g'])}." if "g" in finite and best != "g" else "."))
        verdicts = table_iii_verdicts(claims, metric)
        if verdicts:
            out += verdicts
        elif "g" in finite:
            out.append(f"Whether a difference between two conditions is more than the spread over test images is "
                       f"the claims table's verdict (notebook 08); this run has no claims table on {metric}.")
    blind, collapsed = blind_sentences(runs, "condition", conds, lambda c: "crt", lambda c: c, lambda c: f"({c})")
    out += blind
    dest, dest_numbers = destination_sentences(runs, streams)
    out += dest
    return Takeaways(out or ["No finished ablation run had a finite score."],
                     numbers={"scores": scores, "dest": dest_numbers, "distinct": collapsed})


def context_removal(runs: Any, metric: str = "CIDEr-D") -> tuple[float, str]:
    """(change, direction) when the context stream is removed, (f) − (g) of the per-condition means of the per-run
    ``metric``: "up", "down", or "no change" under 0.05. The exercise's expected answers."""
    per = runs.groupby("condition")[metric].mean()
    if not {"f", "g"} <= set(per.index):
        raise ValueError(f"the runs have no finished (f) and (g) for {metric}: conditions {sorted(per.index)}")
    change = float(per["f"] - per["g"])
    return change, "up" if change >= 0.05 else ("down" if change <= -0.05 else "no change")


def change_answer(before: float, after: float, prediction: str, what: str = "CIDEr-D") -> str:
    """The change from ``before`` to ``after`` and whether the reader's ``prediction`` ("up" or "down") matches
    its sign (a change under 0.05 is "no change"); true whatever the numbers."""
    if prediction not in ("up", "down"):
        raise ValueError(f"prediction must be 'up' or 'down', got {prediction!r}")
    change = after - before
    went = "up" if change >= 0.05 else ("down" if change <= -0.05 else "no change")
    verdict = ("matches" if went == prediction else "does not match")
    return (f"{what} {before:.1f} → {after:.1f} ({change:+.1f}: {went}); your prediction '{prediction}' "
            f"{verdict} this run")

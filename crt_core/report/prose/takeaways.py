""""What this showed": the closing sentences of each notebook, filled from this run's numbers.

Each notebook ends with a cell that calls one function here. The sentences are templates filled by code, so they
cannot contradict the tables above them: a comparison says "higher" or "lower" because the numbers are, and a
test says "significant" or "not significant" because its p-value is. The functions take the plain objects the
notebooks already hold (aggregated DataFrames, dicts of counts) and return :class:`Takeaways`, which renders as
Markdown in Jupyter and as plain text elsewhere. :func:`provenance_footer` is the one-line footer each notebook
prints once, at its very end.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

from crt_core.evaluation.diagnostics import blind_reason, has_spatial_expression, target_blind
from crt_core.evaluation.error_categories import CATEGORIES
from crt_core.report.tables.claims import verdict_phrase
from crt_core.report.tables.paper_numbers import PAPER_ERROR_TOTALS
from crt_core.report.prose.notebook_time import speedup_words
from crt_core.report.tables.provenance import collect_provenance, git_commit
from crt_core.report.tables.table_format import short_spice_reason

ALPHA = 0.05   # the significance level the paired tests are read at


@dataclass
class Takeaways:
    """A titled list of generated sentences."""

    sentences: list[str]
    title: str = "What this showed"
    numbers: dict[str, Any] = field(default_factory=dict)   # the values the sentences were filled from

    def markdown(self) -> str:
        return f"### {self.title}\n\n" + "\n".join(f"- {s}" for s in self.sentences)

    def _repr_markdown_(self) -> str:
        return self.markdown()

    def __str__(self) -> str:
        return f"{self.title}:\n" + "\n".join(f"- {s}" for s in self.sentences)


def _num(x: Any, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{float(x):.{digits}f}"


def _compare(a: float, b: float, tol: float = 0.05) -> str:
    if not (math.isfinite(a) and math.isfinite(b)):
        return "cannot be compared with"
    if abs(a - b) <= tol:
        return "is level with"
    return "is above" if a > b else "is below"


def _mean(agg: Any, key_col: str, key: str, metric: str) -> float:
    rows = agg[agg[key_col] == key]
    col = f"{metric} mean"
    if not len(rows) or col not in rows:
        return float("nan")
    value = rows[col].iloc[0]
    return float(value) if value is not None else float("nan")


# ---- 01 ---------------------------------------------------------------------------------------------------
def data_takeaways(counts: Mapping[str, Mapping[str, Any]], shared_images: int, vocab_size: int,
                   test_oov_rate: float, validation_errors: int) -> Takeaways:
    """Notebook 01: the splits, their separation, the vocabulary and the validation report."""
    parts = ", ".join(f"{name} {c.get('images', '?')} images / {c.get('instructions', '?')} instructions"
                      for name, c in counts.items())
    return Takeaways([
        f"The dataset validated with {validation_errors} error{'s' * (validation_errors != 1)}.",
        f"The split is {parts}; {shared_images} image{'s' * (shared_images != 1)} "
        f"{'are' if shared_images != 1 else 'is'} shared between splits"
        + (" (the split is by image, as in the paper)." if shared_images == 0 else ", which leaks test images."),
        f"The vocabulary built on train has {vocab_size} tokens; {test_oov_rate:.2%} of the test tokens are "
        f"outside it.",
    ], numbers={"shared_images": shared_images, "vocab_size": vocab_size})


# ---- 02 ---------------------------------------------------------------------------------------------------
def _seconds(x: float) -> str:
    """A measured time with the digits that make the ratio of two of them readable (0.104 s, 2.5 s, 120 s)."""
    return f"{x:.0f} s" if x >= 10 else (f"{x:.1f} s" if x >= 1 else f"{x:.3f} s")


def features_takeaways(first_s: float, second_s: float, cache_hit: bool, feat_dim: int, n_regions: int,
                       worked_example_error: float, first_hit: bool | None = None) -> Takeaways:
    """Notebook 02: the cache, the feature size and the worked Λ example. ``first_hit``: whether the first call
    already found the cache (it was built by an earlier run), so that neither time is a build time."""
    times = f"{_seconds(first_s)}, then {_seconds(second_s)}"
    if first_hit:
        cache = (f"Both feature calls read the cache, which an earlier run had built ({times}); the second was "
                 f"{speedup_words(first_s, second_s)}, and neither time includes computing features.")
    elif first_hit is False:
        cache = (f"The first feature call computed the features and the second {'hit' if cache_hit else 'missed'} "
                 f"the cache ({times}): {speedup_words(first_s, second_s)}.")
    else:
        cache = (f"The second feature call {'hit' if cache_hit else 'missed'} the cache and was "
                 f"{speedup_words(first_s, second_s)} ({times}).")
    return Takeaways([
        f"Each region is a {feat_dim}-d feature; the example sample has {n_regions} real regions in the CRB order "
        f"[targ, dest, cont…].",
        cache,
        f"Λ computed term by term and by `geometry.displacement` differ by at most {worked_example_error:.1e}.",
    ], numbers={"first_s": first_s, "second_s": second_s, "feat_dim": feat_dim, "n_regions": n_regions,
                "worked_example_error": worked_example_error})


# ---- 03 ---------------------------------------------------------------------------------------------------
def _distinct_counts(runs: Any, key_col: str, key: str) -> list[int]:
    rows = runs[runs[key_col] == key] if runs is not None and key_col in runs else []
    if not len(rows) or "distinct_sentences" not in rows:
        return []
    return [int(v) for v in rows.sort_values("seed")["distinct_sentences"] if v is not None and v == v]


def blind_sentences(runs: Any, key_col: str, keys: Sequence[str], method_of: Any, condition_of: Any,
                     name_of: Any) -> tuple[list[str], dict[str, list[int]]]:
    """For every target-blind key (:func:`crt_core.evaluation.diagnostics.target_blind`) with runs: one sentence
    with its distinct-sentence counts per seed, that this is by design, and where its checkpoint was chosen;
    also {key: counts} for the comparisons."""
    out, counts = [], {}
    for key in keys:
        if not target_blind(method_of(key), condition_of(key)):
            continue
        n = _distinct_counts(runs, key_col, key)
        if not n:
            continue
        counts[key] = n
        rows = runs[runs[key_col] == key].sort_values("seed")
        images = int(rows["test_images"].iloc[0]) if "test_images" in rows else None
        epochs = ([float(e) for e in rows["best_epoch"] if e is not None and e == e] if "best_epoch" in rows else [])
        how = ("collapses to one or two sentences" if max(n) <= 2 else "writes only a few distinct sentences")
        when = (f"; its checkpoint was chosen at epoch {_list_words([f'{e:.2f}' for e in epochs])}, which is "
                "acceptable for an output that cannot depend on the target" if epochs else "")
        out.append(f"{name_of(key)} writes {_list_words(n)} distinct sentence{'s' * (max(n) != 1)}"
                   + (f" for the {images} test images" if images else "")
                   + (" (one count per seed, in seed order)" if len(n) > 1 else "")
                   + f": {blind_reason(method_of(key), condition_of(key))}, so it {how} by design, with the "
                   f"same inputs as in the paper{when}.")
    return out, counts


def _list_words(values: Sequence[Any]) -> str:
    vals = [str(v) for v in values]
    return vals[0] if len(vals) == 1 else ", ".join(vals[:-1]) + " and " + vals[-1]


def methods_takeaways(agg: Any, metric: str = "CIDEr-D",
                      paper: Mapping[str, Mapping[str, tuple[float, float]]] | None = None,
                      runs: Any = None) -> Takeaways:
    """Notebook 03: which method is best on ``metric``, CRT against the others, and destination accuracy.
    ``paper``: the paper's Table II (:data:`crt_core.report.tables.paper_numbers.PAPER_TABLE_II`, method → metric →
    (mean, std)); ``runs``: the per-run rows (``load_results``), whose distinct-sentence counts say which methods
    collapsed because they are given no target (SAT, ORT)."""
    methods = list(agg["method"])
    scores = {m: _mean(agg, "method", m, metric) for m in methods}
    finite = {m: v for m, v in scores.items() if math.isfinite(v)}
    blind, collapsed = blind_sentences(runs, "method", methods, lambda m: m, lambda m: "g", str.upper)
    note = (lambda m: f" (it writes {_list_words(collapsed[m])} distinct sentence{'s' * (max(collapsed[m]) != 1)})"
            if m in collapsed else "")
    out = []
    if finite:
        best = max(finite, key=finite.get)
        n = int(agg[agg["method"] == best]["n"].iloc[0])
        out.append(f"On {metric}, the best method is {best.upper()} ({_num(finite[best])}, mean of {n} "
                   f"seed{'s' * (n != 1)}).")
    if "crt" in finite:
        for other in (m for m in methods if m != "crt" and m in finite):
            out.append(f"CRT's {metric} {_num(finite['crt'])} {_compare(finite['crt'], finite[other])} "
                       f"{other.upper()}'s {_num(finite[other])}{note(other)}.")
    out += blind
    dest = {m: _mean(agg, "method", m, "dest_accuracy") for m in methods}
    if math.isfinite(dest.get("crt", float("nan"))):
        blind_dest = [f"{m.upper()} {_num(v)}" for m, v in dest.items() if m != "crt" and math.isfinite(v)]
        out.append(f"CRT names the requested bin in {_num(dest['crt'])}% of its sentences"
                   + (f"; the methods that are not given the destination: {', '.join(blind_dest)}."
                      if blind_dest else "."))
    paper_value = (paper or {}).get("crt", {}).get(metric)
    if paper_value is not None and "crt" in finite:
        out.append(f"The paper's CRT {metric} is {_num(paper_value[0])}; ours is {_num(finite['crt'])} on this "
                   f"profile's data, which is not the paper's data unless the profile reads real PFN-PIC.")
    return Takeaways(out or ["No finished run had a finite score, so nothing can be compared."],
                     numbers={"scores": scores, "dest_accuracy": dest, "distinct": collapsed})


# ---- 04 ---------------------------------------------------------------------------------------------------
# ablation_takeaways and change_answer live in crt_core.report.prose.ablation_takeaways (verdicts from the claims rows)


# ---- 05 ---------------------------------------------------------------------------------------------------
# attention_takeaways lives in crt_core.report.prose.attention_reading (it reads TokenAttention records)


# ---- error analysis ---------------------------------------------------------------------------------------
def error_takeaways(counts: Any, n_sampled: int, generated: Sequence[str] | None = None) -> Takeaways:
    """The error-analysis notebook: automatic counts per category, what still needs a person, and, given the
    sampled ``generated`` sentences, how many hold a spatial expression at all (SE can only count those)."""
    rows = {r["category"]: r for _, r in counts.iterrows()}
    done = [f"{c} {int(r['count'])}" for c, r in rows.items() if c in CATEGORIES and r["count"] is not None
            and str(r["count"]) != "<NA>"]
    open_ = [c for c, r in rows.items() if c in CATEGORIES and r["labelled by"] == "not annotated"]
    out = [f"Of {n_sampled} sampled CRT outputs, the labelled categories count " + (", ".join(done) or "nothing")
           + "."]
    if generated is not None:
        spatial = sum(has_spatial_expression(str(g)) for g in generated)
        se = rows.get("SE")
        se_count = se["count"] if se is not None else None
        known = se_count is not None and str(se_count) != "<NA>"
        if spatial == 0:
            out.append(f"None of the {len(generated)} sampled sentences holds a spatial referring expression, so no "
                       "spatial expression can be false"
                       + (f" and SE is {int(se_count)} for that reason, not because CRT's spatial expressions are "
                          f"right." if known else "."))
        else:
            out.append(f"{spatial} of the {len(generated)} sampled sentences hold a spatial referring expression"
                       + (f"; SE counts {int(se_count)} of them as false in the scene." if known else "."))
    if open_:
        out.append(f"{', '.join(open_)} {'is' if len(open_) == 1 else 'are'} not annotated yet: a person must label "
                   f"{'it' if len(open_) == 1 else 'them'}, so the total is not comparable with the paper's {PAPER_ERROR_TOTALS['errors']} yet.")
    return Takeaways(out)


# ---- augmentation -----------------------------------------------------------------------------------------
def augmentation_takeaways(effect: Mapping[str, Any], alpha: float = ALPHA) -> Takeaways:
    """The augmentation notebook: one comparison's paired difference per accuracy and the conclusion, either way
    (``effect`` from ``augmentation_study.augmentation_effect``, which names its two arms)."""
    n = int(effect.get("paired seeds", 0))
    what = (f"'{effect['arm']}' instead of '{effect['against']}'" if "arm" in effect
            else "the augmented set instead of train alone")
    out = []
    for col, name in (("test target accuracy", "target"), ("test dest accuracy", "destination")):
        d, p = effect[f"{col} difference"], effect[f"{col} p"]
        direction = "raised" if d > 0 else ("lowered" if d < 0 else "left unchanged")
        if not math.isfinite(p):
            verdict = (f"no paired test is possible ({n} paired seed{'s' * (n != 1)}, or identical results), so "
                       f"this is no evidence either way")
        elif p < alpha:
            verdict = f"significant at α = {alpha} (paired t-test p = {p:.3g})"
        else:
            verdict = (f"not significant at α = {alpha} (paired t-test p = {p:.3g}): these {n} seeds do not show "
                       f"a change")
        change = (f"{direction} the listener's {name} accuracy by {abs(d):.2f} points on average" if d != 0
                  else f"left the listener's {name} accuracy unchanged on average")
        out.append(f"Training on {what} {change}; {verdict}.")
    return Takeaways(out, numbers={k: v for k, v in effect.items() if isinstance(v, float)})


def _interval_words(cis: Sequence[Any]) -> tuple[int, int]:
    """(seeds whose interval lies above 0, seeds whose interval lies below 0)."""
    return sum(float(lo) > 0 for lo, _ in cis), sum(float(hi) < 0 for _, hi in cis)


RERANK_CLAIM = ("CRT + listener reranking above CRT", "unique id. (look-alikes)")   # claims.rerank_rows' row
CHANCE_DEST = 25.0              # a guess among the four bins


def rerank_takeaways(summary: Any, claim: Any = None) -> Takeaways:
    """The reranking section: per method, the plain → reranked unique-identification share and how many seeds'
    own 95% intervals exclude 0, the verdict only from the claims row ``claim`` (``claims.rerank_rows``: each
    target's hit averaged over the seeds, one paired image bootstrap; :func:`claims.verdict_phrase`), why the two
    can differ, the destination accuracy and BLEU-4 before and after (and where a destination comes from the
    listener alone), and the cost in speed; from the numbers."""
    out = []
    if summary is None or len(summary) == 0:
        return Takeaways(["No run was reranked, so nothing can be said about reranking."])
    for prefix, name in (("crt", "CRT"), ("aben", "ABEN")):
        sub = summary[summary["run_id"].str.contains(f"_{prefix}_g_s")]
        if sub.empty:
            continue
        up, down = _interval_words(list(sub["gain_ci95"]))
        n = len(sub)
        side = (f"each seed's own 95% image-bootstrap interval of the gain excludes 0 in {up + down} of {n} seed(s)"
                + (f" ({up} above, {down} below)" if up and down else ""))
        parts = [f"{name}, {n} seed(s): unique identification of look-alike targets goes from "
                 f"{_num(sub['plain_unique_id'].mean())}% with plain beam search to "
                 f"{_num(sub['unique_id_share'].mean())}% reranked; {side}"]
        if prefix == "crt" and claim is not None:
            parts.append("the claims table tests all seeds at once (each target's hit averaged over the seeds, "
                         f"then one paired bootstrap over images): {verdict_phrase(claim)}")
            if up + down < n and claim.verdict != "not shown":
                parts.append("one seed alone gives a wider interval than the seeds averaged per target, so a "
                             "difference too small for a single seed can still show over all of them")
        elif prefix == "crt":
            parts.append("the verdict is the claims table's (notebook 08), which tests all seeds at once")
        changes = []
        for plain_col, col, what, unit in (("plain_dest_accuracy", "dest_accuracy", "destination accuracy", "%"),
                                           ("plain_BLEU4", "BLEU4", "BLEU-4", "")):
            if plain_col in sub and col in sub and sub[plain_col].notna().all():
                a, b = float(sub[plain_col].mean()), float(sub[col].mean())
                verb = "raises" if b - a >= 0.05 else ("lowers" if b - a <= -0.05 else "leaves")
                changes.append(f"{verb} {what} {'at' if verb == 'leaves' else 'from'} {_num(a)}{unit}"
                               + ("" if verb == "leaves" else f" to {_num(b)}{unit}"))
        if changes:
            parts.append("reranking " + " and ".join(changes))
        else:
            parts.append(f"at BLEU-4 {_num(sub['BLEU4'].mean())}")
        if prefix == "aben" and "plain_dest_accuracy" in sub and sub["plain_dest_accuracy"].notna().all():
            a, b = float(sub["plain_dest_accuracy"].mean()), float(sub["dest_accuracy"].mean())
            if b - a >= 20.0 and a <= CHANCE_DEST + 10.0:
                parts.append(f"ABEN reads the image and the target but no destination, so its own sentences name "
                             f"the right bin about as often as a guess among four ({_num(CHANCE_DEST, 0)}%); the "
                             "reranked bin comes from the reranking listener, which is given the requested "
                             "destination and prefers the candidates that name it")
        parts.append(f"CIDEr-D {_num(sub['CIDEr-D'].mean())} reranked, decoding {_num(sub['slowdown'].mean())}× "
                     f"slower ({_num(sub['sentences_per_s'].mean(), 0)} against "
                     f"{_num(sub['plain_sentences_per_s'].mean(), 0)} sentences/s)")
        out.append("; ".join(parts) + ".")
    return Takeaways(out or ["No CRT or ABEN run was reranked."])


# ---- tables -----------------------------------------------------------------------------------------------
def tables_takeaways(tables: Mapping[str, Any], n_runs: int, n_files: int, missing: Sequence[str] = (),
                     listener_scored: int | None = None) -> Takeaways:
    """The tables notebook: what was written, from how many runs, which of the grid's runs were missing (their
    cells read *missing*) and how many runs carried the listener's scores (notebook 07)."""
    rows = ", ".join(f"{key} {len(t.rows)} rows" for key, t in tables.items())
    out = [f"{n_runs} finished runs gave {len(tables)} tables ({rows}), written as {n_files} files."]
    if missing:
        out.append(f"{len(missing)} run(s) of the grid were not finished (for example {missing[0]}); their cells "
                   "say 'missing', not a number.")
    else:
        out.append("Every run of the grid was finished, so no cell is 'missing' for want of a run.")
    if listener_scored is not None:
        out.append(f"The listener's [extra] columns cover {listener_scored} of the {n_runs} runs"
                   + ("." if listener_scored == n_runs else "; the others were not scored (notebook 07 scores them)."))
    out.append("Every table carries the same provenance footer, so each number traces to its data, weights, seeds "
               "and commit.")
    return Takeaways(out, numbers={"runs": n_runs, "missing": len(missing), "listener_scored": listener_scored})


# ---- provenance -------------------------------------------------------------------------------------------
def provenance_footer(profile: Any, results_dir: Any = None) -> str:
    """One short line: profile, data folder and source, seeds, device, commit and date (plus the runs' backbone
    and SPICE status when ``results_dir`` holds runs of this profile)."""

    parts = [f"profile {profile.name}", f"data {profile.data.data_root} ({profile.data.source})",
             f"seeds {list(profile.seeds)}", f"device {profile.train.device}"]
    if results_dir is not None:
        prov = collect_provenance(profile.name, results_dir)
        spice = prov["SPICE"]
        parts += [f"backbone {prov['backbone']}",
                  "SPICE available" if spice.get("available now")
                  else f"SPICE n/a ({short_spice_reason(str(spice.get('reason now')))})"]
    parts += [f"commit {git_commit()}", datetime.now(timezone.utc).strftime("%Y-%m-%d")]
    return "provenance: " + " | ".join(parts)

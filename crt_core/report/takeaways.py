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

from crt_core.evaluation.error_categories import CATEGORIES
from crt_core.report.provenance import collect_provenance, git_commit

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
def features_takeaways(first_s: float, second_s: float, cache_hit: bool, feat_dim: int, n_regions: int,
                       worked_example_error: float) -> Takeaways:
    """Notebook 02: the cache, the feature size and the worked Λ example."""
    speed = (f"{first_s / second_s:.0f}× faster" if second_s > 0 and first_s > second_s else "not faster")
    return Takeaways([
        f"Each region is a {feat_dim}-d feature; the example sample has {n_regions} real regions in the CRB order "
        f"[targ, dest, cont…].",
        f"The second feature call {'hit' if cache_hit else 'missed'} the cache and was {speed} "
        f"({first_s:.2f} s, then {second_s:.3f} s).",
        f"Λ computed term by term and by `geometry.displacement` differ by at most {worked_example_error:.1e}.",
    ])


# ---- 03 ---------------------------------------------------------------------------------------------------
def methods_takeaways(agg: Any, metric: str = "CIDEr-D", paper: Mapping[str, float] | None = None) -> Takeaways:
    """Notebook 03: which method is best on ``metric``, CRT against the others, and destination accuracy."""
    methods = list(agg["method"])
    scores = {m: _mean(agg, "method", m, metric) for m in methods}
    finite = {m: v for m, v in scores.items() if math.isfinite(v)}
    out = []
    if finite:
        best = max(finite, key=finite.get)
        n = int(agg[agg["method"] == best]["n"].iloc[0])
        out.append(f"On {metric}, the best method is {best.upper()} ({_num(finite[best])}, mean of {n} "
                   f"seed{'s' * (n != 1)}).")
    if "crt" in finite:
        for other in (m for m in methods if m != "crt" and m in finite):
            out.append(f"CRT's {metric} {_num(finite['crt'])} {_compare(finite['crt'], finite[other])} "
                       f"{other.upper()}'s {_num(finite[other])}.")
    dest = {m: _mean(agg, "method", m, "dest_accuracy") for m in methods}
    if math.isfinite(dest.get("crt", float("nan"))):
        blind = [f"{m.upper()} {_num(v)}" for m, v in dest.items() if m != "crt" and math.isfinite(v)]
        out.append(f"CRT names the requested bin in {_num(dest['crt'])}% of its sentences"
                   + (f"; the methods that are not given the destination: {', '.join(blind)}." if blind else "."))
    if paper and "crt" in finite and "crt" in paper:
        out.append(f"The paper's CRT {metric} is {_num(paper['crt'])}; ours is {_num(finite['crt'])} on this "
                   f"profile's data, which is not the paper's data unless the profile reads real PFN-PIC.")
    return Takeaways(out or ["No finished run had a finite score, so nothing can be compared."],
                     numbers={"scores": scores, "dest_accuracy": dest})


# ---- 04 ---------------------------------------------------------------------------------------------------
def ablation_takeaways(agg: Any, streams: Mapping[str, Sequence[str]], metric: str = "CIDEr-D") -> Takeaways:
    """Notebook 04: the best condition, and destination accuracy with and without x_dest against chance.

    Chance for the destination is 1/3 when a sentence names one of the three bins other than the target's
    source bin, and 1/4 over all four bins; both are stated.
    """
    conds = list(agg["condition"])
    scores = {c: _mean(agg, "condition", c, metric) for c in conds}
    finite = {c: v for c, v in scores.items() if math.isfinite(v)}
    out = []
    if finite:
        best = max(finite, key=finite.get)
        out.append(f"On {metric}, the best condition is ({best}) with {_num(finite[best])}"
                   + (f"; the full model (g) has {_num(finite['g'])}." if "g" in finite and best != "g" else "."))
    dest = {c: _mean(agg, "condition", c, "dest_accuracy") for c in conds}
    with_d = [v for c, v in dest.items() if "destination" in streams.get(c, ()) and math.isfinite(v)]
    without = [v for c, v in dest.items() if "destination" not in streams.get(c, ()) and math.isfinite(v)]
    if with_d and without:
        mw, mo = sum(with_d) / len(with_d), sum(without) / len(without)
        rel = "above" if mo > 100 / 3 + 1 else ("below" if mo < 25 - 1 else "between")
        out.append(f"Conditions with x_dest name the requested bin in {_num(mw)}% of sentences on average, those "
                   f"without it in {_num(mo)}%; without x_dest that is {rel} chance "
                   + ("(25% over four bins, 33.3% over the three bins other than the source)." if rel != "between"
                      else "levels (between 25% over four bins and 33.3% over three)."))
    return Takeaways(out or ["No finished ablation run had a finite score."], numbers={"scores": scores,
                                                                                      "dest_accuracy": dest})


# ---- 05 ---------------------------------------------------------------------------------------------------
def attention_takeaways(shares: Any, picks: Sequence[Any], sentence: str) -> Takeaways:
    """Notebook 05: where the last decoder layer looked while writing one sentence, and the picked examples."""
    mean = shares.mean()
    top = mean.idxmax()
    successes = sum(bool(p.is_success) for p in picks)
    return Takeaways([
        f"Writing \"{sentence}\", the last decoder layer put on average {mean['target']:.0%} of its attention on "
        f"the target, {mean['destination']:.0%} on the destination and {mean['context']:.0%} on the context "
        f"(most on the {top}).",
        f"{successes} of the {len(picks)} picked examples are successes by the stated rule "
        f"(right bin and at least the median per-sample CIDEr-D).",
    ], numbers={"shares": mean.to_dict(), "successes": successes})


# ---- error analysis ---------------------------------------------------------------------------------------
def error_takeaways(counts: Any, n_sampled: int) -> Takeaways:
    """The error-analysis notebook: automatic counts per category, and what still needs a person."""
    rows = {r["category"]: r for _, r in counts.iterrows()}
    done = [f"{c} {int(r['count'])}" for c, r in rows.items() if c in CATEGORIES and r["count"] is not None
            and str(r["count"]) != "<NA>"]
    open_ = [c for c, r in rows.items() if c in CATEGORIES and r["labelled by"] == "not annotated"]
    out = [f"Of {n_sampled} sampled CRT outputs, the labelled categories count " + (", ".join(done) or "nothing")
           + "."]
    if open_:
        out.append(f"{', '.join(open_)} {'is' if len(open_) == 1 else 'are'} not annotated yet: a person must label "
                   f"{'it' if len(open_) == 1 else 'them'}, so the total is not comparable with the paper's 43 yet.")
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


def rerank_takeaways(summary: Any) -> Takeaways:
    """The reranking section: per method, the plain → reranked unique-identification share with the gain's
    interval, what it cost on BLEU-4 / CIDEr-D and in speed; one sentence per method, from the numbers."""
    out = []
    if summary is None or len(summary) == 0:
        return Takeaways(["No run was reranked, so nothing can be said about reranking."])
    for prefix, name in (("crt", "CRT"), ("aben", "ABEN")):
        sub = summary[summary["run_id"].str.contains(f"_{prefix}_g_s")]
        if sub.empty:
            continue
        holds = sum(float(lo) > 0 for lo, _ in sub["gain_ci95"])
        out.append(f"{name}, {len(sub)} seed(s): the reranked output {_compare(sub['unique_id_share'].mean(), sub['plain_unique_id'].mean())} "
                   f"plain beam search on unique identification of look-alike targets "
                   f"({_num(sub['plain_unique_id'].mean())} → {_num(sub['unique_id_share'].mean())}%; the gain's 95% "
                   f"image-bootstrap interval excludes 0 in {holds} of {len(sub)} seed(s)), at BLEU-4 "
                   f"{_num(sub['BLEU4'].mean())} and CIDEr-D {_num(sub['CIDEr-D'].mean())}, decoding "
                   f"{_num(sub['slowdown'].mean())}× slower ({_num(sub['sentences_per_s'].mean(), 0)} against "
                   f"{_num(sub['plain_sentences_per_s'].mean(), 0)} sentences/s).")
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
        parts += [f"backbone {prov['backbone']}", f"SPICE {str(prov['SPICE']).split(' (')[0]}"]
    parts += [f"commit {git_commit()}", datetime.now(timezone.utc).strftime("%Y-%m-%d")]
    return "provenance: " + " | ".join(parts)

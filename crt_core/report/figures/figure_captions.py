"""What to see in each notebook figure: the caption printed under it, generated from the figure's own data.

Every number a caption states is computed here from the same inputs the figure function draws, so a caption
cannot drift from its figure. Each function returns a :class:`crt_core.report.prose.takeaways.Takeaways` titled "What to see in the
figure" (Markdown in Jupyter, plain text elsewhere) whose ``numbers`` hold the values the sentences were filled
from. :func:`check_caption` is the test-side guard: it says which expected values a caption does not state
beside their subject.
"""
from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from crt_core.config import ABLATIONS
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET
from crt_core.report.figures.attention_viz import TokenAttention
from crt_core.report.figures.encoder_viz import key_role_shares
from crt_core.report.figures.pick_rule import CATEGORY_NAMES, LOWEST
from crt_core.report.figures.figures import augmentation_intervals, target_query_row, top_keys
from crt_core.report.prose.takeaways import Takeaways
from crt_core.report.figures.viz import read_jsonl, run_aux_loss

TITLE = "What to see in the figure"
CONCENTRATED = 2.0   # a key column "stands out" in a caption when it gets at least this many times an even share
_NUMBER = re.compile(r"(?<![\w.])[-+−]?\d[\d,]*(?:\.\d+)?")


class CaptionMismatch(ValueError):
    """A caption does not state a value it should."""


def numbers_in(text: str) -> list[float]:
    """Every number written in ``text`` ("1,234", "78%", "−3.2"; "(g)" gives none), in order."""
    return [float(m.replace(",", "").replace("−", "-")) for m in _NUMBER.findall(text)]


def clauses(text: str) -> list[str]:
    """``text`` cut at sentence ends (a full stop before a capital), semicolons and line breaks: the clause is
    where a number's subject is named."""
    return [c.strip() for c in re.split(r"(?<=[.!?])\s+(?=[A-Z])|;\s*|\n+", text) if c.strip()]


def check_caption(caption: Takeaways | str, expected: Mapping[str, float], tol: float = 0.051) -> None:
    """Raise :class:`CaptionMismatch` unless, for every ``expected`` item {subject: value}, some clause of
    ``caption`` (:func:`clauses`) that names the subject (contains that text) states the value (on the
    caption's own scale, e.g. 78 for "78%") within ``tol``; the subject's own digits do not count."""
    text = caption if isinstance(caption, str) else str(caption)
    wrong = {}
    for subject, value in expected.items():
        found = [x for c in clauses(text) if subject in c for x in numbers_in(c.replace(subject, " "))]
        if not any(abs(value - x) <= tol for x in found):
            wrong[subject] = (value, found if found else "subject not named")
    if wrong:
        raise CaptionMismatch(f"caption does not state {{subject: (expected, numbers found with it)}} {wrong}: "
                              f"{text!r}")


def _summary(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "summary.json"
    if not path.is_file():
        return {}
    return json.loads(path.read_text(encoding="utf-8"))


def _best(valid: Sequence[Mapping[str, Any]]) -> tuple[float, int]:
    row = max(valid, key=lambda r: (r["value"], -r["samples"]))
    return float(row["value"]), int(row["samples"])


# ---- notebook 02 ------------------------------------------------------------------------------------------
def geometry_caption(source: str, omega_g: np.ndarray, labels: Sequence[str],
                     initial: np.ndarray | None = None) -> Takeaways:
    """Under the Λ and ω_G heatmaps: which model the ω_G comes from (``source``, a sentence), how much of the
    head's (R, R) map ``omega_g`` is gated off (ω_G = 0, so eq. 6 gives that pair no weight whatever the features
    say), the target row's largest key and, given ``initial`` (the same head's ω_G before training, same seed),
    how much training changed it (Pearson correlation over the pairs)."""
    g = np.asarray(omega_g, dtype=float)
    zero = float((g <= 0).mean())
    row = g[list(labels).index("targ")] if "targ" in labels else g[0]
    top = int(np.argmax(row))
    out = [source,
           f"{zero:.0%} of the {g.shape[0]} × {g.shape[1]} pairs have ω_G = 0: eq. (6) gives those keys no weight "
           f"whatever their features; the others are scaled by ω_G before the softmax.",
           f"In the target's row ω_G is largest for {labels[top]} ({row[top]:.2f}, the row's mean is "
           f"{row.mean():.2f})."]
    numbers: dict[str, Any] = {"zero_share": zero, "target_top": labels[top], "target_top_value": float(row[top])}
    if initial is not None:
        r = float(np.corrcoef(g.ravel(), np.asarray(initial, dtype=float).ravel())[0, 1])
        numbers["correlation_with_initial"] = r
        out.append(f"Against the same head before training (same seed) the correlation over the pairs is r = "
                   f"{r:.2f}: " + ("training left this head's geometric weights nearly as initialised, so read "
                                   "the pattern as the random W_G's, not a learned layout." if r >= 0.8 else
                                   "training reshaped this head's geometric weights."))
    return Takeaways(out, title=TITLE, numbers=numbers)


# ---- notebook 03 ------------------------------------------------------------------------------------------
def training_curves_caption(run_dirs: Mapping[str, str | Path], seed: int) -> Takeaways:
    """Under :func:`.viz.training_curves`: the one seed shown, each run's best validation score and where,
    why the lines end where they do, and what ABEN's dashed total loss adds."""
    best, ends, aux = {}, {}, {}
    metric = "selection metric"
    for label, run_dir in run_dirs.items():
        run_dir = Path(run_dir)
        valid = read_jsonl(run_dir / "curves" / "valid.jsonl")
        loss = read_jsonl(run_dir / "curves" / "loss.jsonl")
        if valid:
            metric = valid[0]["selection_metric"]
            best[label] = _best(valid)
            ends[label] = (int(valid[-1]["samples"]), _summary(run_dir).get("stop_reason", "unknown"))
        what = run_aux_loss(run_dir)
        if loss and what is not None:
            tail = loss[-max(1, len(loss) // 10):]
            aux[label] = (what[1], float(np.mean([r["caption_loss"] for r in tail])),
                          float(np.mean([r["loss"] for r in tail])))
    out = [f"Seed {seed} of each method only (the tables average every seed)."]
    if best:
        ranked = sorted(best.items(), key=lambda kv: -kv[1][0])
        out.append(f"Best valid {metric}: " + "; ".join(f"{m} {v:.1f} at {s:,} samples" for m, (v, s) in ranked)
                   + ".")
        out.append("The lines end where training stopped: " + "; ".join(
            f"{m} after {s:,} samples ({why})" for m, (s, why) in ends.items()) + ".")
    for label, (what, caption, total) in aux.items():
        out.append(f"{label}'s training loss adds its {what} to eq. (13): over the last tenth of training its "
                   f"caption loss (solid) is {caption:.1f} and its total (dashed) {total:.1f} per sample. "
                   f"Compare methods on the solid lines.")
    return Takeaways(out, title=TITLE, numbers={"best": best, "aux": aux})


# ---- notebook 04 ------------------------------------------------------------------------------------------
def ablation_curves_caption(run_dirs: Mapping[str, str | Path], seed: int, reference: str = "g") -> Takeaways:
    """Under :func:`.figures.ablation_curves_figure`: each condition's best validation score (seed ``seed``),
    ranked, and the gap of the best condition without each stream to the full model."""
    best, metric = {}, "selection metric"
    for cond, run_dir in run_dirs.items():
        valid = read_jsonl(Path(run_dir) / "curves" / "valid.jsonl")
        if valid:
            metric = valid[0]["selection_metric"]
            best[cond] = _best(valid)
    if not best:
        return Takeaways(["No condition has a validation curve yet."], title=TITLE)
    ranked = sorted(best.items(), key=lambda kv: -kv[1][0])
    out = [f"Seed {seed} only. Best valid {metric} per condition: "
           + "; ".join(f"({c}) {v:.1f}" for c, (v, _) in ranked) + "."]
    if reference in best:
        ref = best[reference][0]
        for stream in ("context", "destination", "target"):
            without = [c for c in best if c != reference and stream not in ABLATIONS[c]]
            if without:
                c = max(without, key=lambda x: best[x][0])
                out.append(f"Without {stream}, the best is ({c}) at {best[c][0]:.1f}, {ref - best[c][0]:.1f} "
                           f"below ({reference})'s {ref:.1f}."
                           if best[c][0] <= ref else
                           f"Without {stream}, ({c}) reaches {best[c][0]:.1f}, {best[c][0] - ref:.1f} above "
                           f"({reference})'s {ref:.1f} on this seed.")
    return Takeaways(out, title=TITLE, numbers={"best": {c: v for c, (v, _) in best.items()}})


# ---- notebook 05 ------------------------------------------------------------------------------------------
def token_attention_caption(att: TokenAttention) -> Takeaways:
    """Under :func:`.attention_viz.token_attention_figure`: the sentence's mean share per role, how thinly the
    context's share is spread, and the tokens that look most at the target and at the destination."""
    shares = att.shares()
    mean = shares.mean()
    context_cols = list(np.flatnonzero(np.asarray(att.roles) == ROLE_CONTEXT))
    per_region = att.weights[:, context_cols].mean(axis=0) if context_cols else np.zeros(1)
    top_target, top_dest = shares["target"].idxmax(), shares["destination"].idxmax()
    thin = per_region.max() * CONCENTRATED <= mean["context"]
    spread = ("the context's share is large only in sum, which is why the left panel adds it up" if thin else
              f"{att.labels[context_cols[int(np.argmax(per_region))]]} takes much of the context's share")
    return Takeaways([
        f"Averaged over the {len(att.tokens)} tokens, {mean['target']:.0%} of the attention goes to the target, "
        f"{mean['destination']:.0%} to the destination and {mean['context']:.0%} to the "
        f"{len(context_cols)} context regions together, at most {per_region.max():.1%} to any one "
        f"of them: {spread}.",
        f"The target's share peaks at '{top_target}' ({shares['target'].max():.0%}), the destination's at "
        f"'{top_dest}' ({shares['destination'].max():.0%}).",
    ], title=TITLE, numbers={"mean": mean.to_dict(), "context_max_region": float(per_region.max())})


def encoder_attention_caption(layers: Sequence[Mapping[str, Any]], head: int | None = None) -> Takeaways:
    """Under :func:`.encoder_viz.encoder_attention_figure`: per layer, the share of ω on the target's, the
    destination's and the context's key columns (:func:`.encoder_viz.key_role_shares`) against an even spread,
    and which layer concentrates most on one column."""
    table = key_role_shares(layers, head)
    out = []
    for layer, r in table.iterrows():
        out.append(f"Layer {layer}: the queries put on average {r['target']:.0%} of ω on the target's column, "
                   f"{r['destination']:.0%} on the destination's and {r['context']:.0%} on the "
                   f"{int(r['regions']) - 2} context columns together (an even spread gives one column "
                   f"{r['uniform']:.0%}).")
    peak = table["target"].idxmax()
    share, ratio = table.loc[peak, "target"], table.loc[peak, "target"] / table.loc[peak, "uniform"]
    if ratio >= CONCENTRATED:
        out.append(f"Look for the bright target column in layer {peak}'s ω: {share:.0%} of the attention, "
                   f"{ratio:.1f} times an even share; ω_G beside it is what the geometry allows, before the "
                   f"features are compared.")
    else:
        out.append(f"No layer singles out the target's column: the largest share, layer {peak}'s, is {share:.0%}, "
                   f"{ratio:.1f} times an even share.")
    return Takeaways(out, title=TITLE, numbers={"shares": table.to_dict("index")})


def attention_on_scene_caption(layer: Mapping[str, Any], roles: Sequence[int], k: int = 8,
                               head: int | None = None, layer_name: str = "the last layer") -> Takeaways:
    """Under :func:`.figures.attention_on_scene_figure`: where the target's query puts its weight by role, its
    heaviest key, and whether the features raise or lower that key against the geometry alone."""
    row = target_query_row(layer, np.asarray(roles), head)
    w, g, labels, roles = row["weights"], row["geometry"], row["labels"], row["roles"]
    share = {name: float(w[roles == code].sum()) for name, code in (("target", ROLE_TARGET),
                                                                    ("destination", ROLE_DESTINATION),
                                                                    ("context", ROLE_CONTEXT))}
    top = top_keys(w[None], 0, 1)[0]
    k = min(k, len(w))
    in_top = float(sum(w[i] for i in top_keys(w[None], 0, k)))
    direction = "raise" if w[top] > g[top] else "lower"
    return Takeaways([
        f"In {layer_name}, the target's query puts {share['target']:.0%} of its attention on the target itself, "
        f"{share['destination']:.0%} on the destination and {share['context']:.0%} on the "
        f"{int((roles == ROLE_CONTEXT).sum())} context regions; its {k} heaviest keys (numbered on the image) hold "
        f"{in_top:.0%}.",
        f"Its heaviest key is {labels[top]} (ω = {w[top]:.2f}); geometry alone (ω_G normalised over the keys) "
        f"would give it {g[top]:.2f}, so the visual features {direction} it.",
    ], title=TITLE, numbers={"shares": share, "top": labels[top], "top_weight": float(w[top]),
                             "top_geometry": float(g[top])})


def _pick_kind(pick: Any) -> str:
    """What one panel is, by the pick rule (:mod:`.pick_rule`), in words."""
    if pick.kind == LOWEST:
        return "the lowest per-sample CIDEr-D, not a failure: the error checker finds no error in any test sample"
    if pick.kind == "failure":
        return (f"a failure, a {CATEGORY_NAMES[pick.error]} ({pick.error}) by the error checker"
                if pick.error in CATEGORY_NAMES else "a failure, a wrong or missing destination")
    if pick.kind == "success (look-alike)":
        how = (f"with a spatial referring expression ({', '.join(pick.spatial)})" if pick.spatial
               else "with no spatial referring expression (its other words leave only the target)")
        return f"a success on a look-alike target: the sentence singles it out {how}"
    return {"best available": "the best remaining sample, not a success",
            "success (no look-alike)": "a success on a target without a look-alike",
            "look-alike, not identified": "a look-alike target no success singles out"}.get(pick.kind, pick.kind)


def qualitative_title(picks: Sequence[Any]) -> str:
    """The caption's title, from the selection: how many panels are successes and whether one is a failure."""
    successes = sum(p.is_success is True for p in picks)
    failure = next((p for p in picks if p.kind == "failure"), None)
    parts = [f"{successes} success{'es' * (successes != 1)}"]
    others = len(picks) - successes - (failure is not None)
    if failure is not None:
        parts.append("1 failure" + (f" ({failure.error})" if failure.error in CATEGORY_NAMES else ""))
    elif any(p.kind == LOWEST for p in picks):
        parts.append("no failure (the error checker finds none)")
    if others and not any(p.kind == LOWEST for p in picks):
        parts.append(f"{others} other{'s' * (others != 1)}")
    return f"What the {len(picks)} panels are: " + ", ".join(parts)


def qualitative_caption(picks: Sequence[Any]) -> Takeaways:
    """Under :func:`.attention_viz.qualitative_figure`: what each panel is, by the pick rule
    (:mod:`.pick_rule`), in a title generated from the selection, and how to read its rank."""
    if not picks:
        return Takeaways(["No picks."], title=TITLE)
    n = picks[0].of
    out = [f"Each title gives the pick's rank by per-sample CIDEr-D among the {n:,} test samples (1 = the "
           f"highest), not the score itself: one sentence's CIDEr-D has no fixed scale."]
    out += [f"{p.key} is rank {p.rank:,} of {p.of:,}: {_pick_kind(p)}; the CRT sentence names bin "
            f"{p.dest_parsed or 'none'} for {p.dest_gold}." for p in picks]
    return Takeaways(out, title=qualitative_title(picks), numbers={"ranks": [p.rank for p in picks]})


def lookalike_caption(comparison: Any, ours: str, theirs: str) -> Takeaways:
    """Under the look-alike panel (:func:`.attention_viz.lookalike_comparison`): how many look-alike test targets
    each run's sentence singles out, and why this target is shown."""
    c = comparison
    n = c.targets
    if n == 0:
        return Takeaways(["No look-alike test target with synthetic metadata: there is nothing to compare."],
                         title=TITLE)
    out = [f"Of the {n:,} look-alike test targets, the {ours} sentence singles out the target for "
           f"{c.ours_only + c.both:,} ({c.ours_only:,} of them where the {theirs} sentence does not) and the "
           f"{theirs} sentence for {c.theirs_only + c.both:,} ({c.theirs_only:,} where the {ours} one does not)."]
    if c.pick is None:
        out.append(f"The {ours} sentence singles out no look-alike target, so there is no panel to show.")
    elif c.ours_only:
        out.append(f"The panel, {c.pick.key}, is the one of those {c.ours_only:,} with the highest per-sample "
                   f"CIDEr-D of the {ours} sentence (rank {c.pick.rank:,} of {c.pick.of:,}).")
    else:
        out.append(f"No target is singled out by the {ours} sentence alone; the panel, {c.pick.key}, is one both "
                   f"single out, the highest per-sample CIDEr-D of the {ours} sentence (rank {c.pick.rank:,} of "
                   f"{c.pick.of:,}).")
    return Takeaways(out, title=TITLE, numbers={"targets": n, "ours_only": c.ours_only,
                                                "theirs_only": c.theirs_only, "both": c.both})


# ---- notebook 07 ------------------------------------------------------------------------------------------
def augmentation_caption(df: Any, level: float = 0.95) -> Takeaways:
    """Under :func:`.figures.augmentation_figure`: per accuracy, each training set's mean and t-interval, and
    the spread of the y axis the figure needs (it does not start at 0)."""
    cells = augmentation_intervals(df, level)
    out = []
    for name in dict.fromkeys(c["accuracy"] for c in cells):
        mine = [c for c in cells if c["accuracy"] == name]
        parts = []
        for c in mine:
            interval = ("" if not math.isfinite(c["low"])
                        else f" [{c['low']:.1f}, {c['high']:.1f}]")
            parts.append(f"{c['training set']} {c['mean']:.1f}{interval}")
        spread = max(c["mean"] for c in mine) - min(c["mean"] for c in mine)
        out.append(f"Listener test {name} accuracy, mean [{level:.0%} t-interval over seeds]: " + "; ".join(parts)
                   + f". The means differ by at most {spread:.1f} points.")
    beyond = [c for c in cells if math.isfinite(c["low"]) and (c["low"] < 0 or c["high"] > 100)]
    if beyond:
        n = len({s for c in cells for s in c["seeds"]})
        out.append(f"With {n} seeds, {len(beyond)} of the intervals reach beyond 0-100 %; the figure cuts them at "
                   f"its axis.")
    out.append("Whether a difference holds across seeds is the paired test's job (the table above and the "
               "closing sentences); the joined grey dots show it seed by seed.")
    return Takeaways(out, title=TITLE, numbers={"cells": cells})

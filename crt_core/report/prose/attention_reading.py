"""Reading one sentence's cross-attention (notebook 05): each role's summed share beside the heaviest single
region, and the closing sentences built from them.

The context has up to 30 regions, the destination one: summed by role, the context can hold most of a token's
attention while no context region holds more than a few percent and the destination alone holds far more.
:func:`read_attention` keeps both views (the sum and per region) so a sentence never calls the sum "where it
looked"; :func:`attention_takeaways` says which region holds the most, per region, while the sentence names the
bin, and what the qualitative picks are by their rule (:mod:`crt_core.report.figures.pick_rule`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from crt_core.evaluation.destination import BIN_NOUNS, DEST_PREPS, HORIZONTAL, VERTICAL, WEAK_PREPS
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET
from crt_core.report.figures.attention_viz import TokenAttention
from crt_core.report.figures.pick_rule import CATEGORY_NAMES, LOWEST
from crt_core.report.prose.takeaways import Takeaways

BIN_WORDS = set(VERTICAL) | set(HORIZONTAL) | BIN_NOUNS


def bin_tokens(tokens: Sequence[str]) -> list[int]:
    """Positions of the words that name the bin: the bin words (``top``, ``left``, ``box`` ...) after the last
    goal or location preposition (``to``, ``into``, ``in`` ...); none when the sentence names no bin."""
    toks = [str(t).lower() for t in tokens]
    start = max((i for i, t in enumerate(toks) if t in DEST_PREPS | WEAK_PREPS), default=-1)
    return [i for i in range(start + 1, len(toks)) if toks[i] in BIN_WORDS]


@dataclass
class RoleReading:
    """Where some tokens' cross-attention went, summed by role and per region (:func:`read_attention`).

    A role's *share* sums its regions (the context's 28 regions against the destination's one); *per region*
    divides it by the role's region count; ``top_context`` is the heaviest single context region. Values are
    means over the tokens read."""

    words: list[str]
    share: dict[str, float]        # role → summed weight
    per_region: dict[str, float]   # role → summed weight / its number of regions
    regions: dict[str, int]        # role → number of regions
    top_context: tuple[str, float]   # (label, weight) of the heaviest single context region
    most_per_region: str           # the region with the most weight: "target", "destination" or a context label

    @property
    def most_in_sum(self) -> str:
        return max(self.share, key=self.share.get)


def read_attention(att: TokenAttention, positions: Sequence[int] | None = None) -> RoleReading:
    """The cross-attention of the tokens at ``positions`` (default all), mean over them, by role and per region:
    the numbers that tell "most on the context" (in sum, over many regions) from "most on the destination"
    (the heaviest single region)."""
    rows = list(range(len(att.tokens))) if positions is None else list(positions)
    if not rows:
        raise ValueError("read_attention: no tokens to read")
    w = att.weights[rows].mean(axis=0)                                       # (R_valid,)
    share, per_region, regions = {}, {}, {}
    for name, role in {"target": ROLE_TARGET, "destination": ROLE_DESTINATION, "context": ROLE_CONTEXT}.items():
        mask = att.roles == role
        regions[name] = int(mask.sum())
        share[name] = float(w[mask].sum())
        per_region[name] = share[name] / regions[name] if regions[name] else 0.0
    context = np.flatnonzero(att.roles == ROLE_CONTEXT)
    top = int(context[np.argmax(w[context])]) if len(context) else None
    top_context = (att.labels[top], float(w[top])) if top is not None else ("none", 0.0)
    single = {"target": per_region["target"] if regions["target"] else -1.0,
              "destination": per_region["destination"] if regions["destination"] else -1.0,
              top_context[0]: top_context[1] if top is not None else -1.0}
    return RoleReading([att.tokens[i] for i in rows], share, per_region, regions, top_context,
                       max(single, key=single.get))


def attention_takeaways(attention: TokenAttention, picks: Sequence[Any]) -> Takeaways:
    """Notebook 05: where the last decoder layer looked while writing one sentence (``attention``, a
    :class:`crt_core.report.figures.attention_viz.TokenAttention`): overall, on the word most on the target, and while naming the bin,
    each role's summed share beside the heaviest single region (:func:`read_attention`: 28
    context regions can outweigh one destination in sum while each holds little); and what the picked examples
    are by the stated rule (:mod:`crt_core.report.figures.pick_rule`)."""
    overall = read_attention(attention)
    n = overall.regions["context"]
    label, top = overall.top_context
    out = [f"Writing \"{attention.sentence}\", the last decoder layer put on average {overall.share['target']:.0%} of "
           f"its attention on the target, {overall.share['destination']:.0%} on the destination and "
           f"{overall.share['context']:.0%} on the {n} context regions together ({overall.per_region['context']:.1%} "
           f"each on average, at most {top:.1%} on one, {label})."]
    most = attention.most_attended()
    target_mass = attention.weights[:, attention.roles == ROLE_TARGET].sum(axis=1)
    out.append(f"The word written with the most attention on the target is '{most}' ({float(target_mass.max()):.0%}).")
    numbers: dict[str, Any] = {"shares": overall.share, "per_region": overall.per_region}
    where = bin_tokens(attention.tokens)
    if where:
        b = read_attention(attention, where)
        words = ", ".join(f"'{w}'" for w in dict.fromkeys(b.words))    # each word once
        winner = b.most_per_region
        name = winner if winner in ("target", "destination") else f"context region {winner}"
        detail = (f"the destination {b.per_region['destination']:.0%}, the target {b.per_region['target']:.0%}, "
                  f"the heaviest context region ({b.top_context[0]}) {b.top_context[1]:.1%}")
        if winner == "destination":
            verdict = "it looked at the destination while naming the bin" + (
                f"; the context's larger sum is spread over its {b.regions['context']} regions"
                if b.most_in_sum == "context" else "")
        else:
            verdict = f"while naming the bin it looked most at the {name}, not at the destination"
        out.append(f"While naming the bin ({words}) it put on average {b.share['destination']:.0%} on the "
                   f"destination, {b.share['context']:.0%} on the {b.regions['context']} context regions together and "
                   f"{b.share['target']:.0%} on the target. Per region the {name} holds the most ({detail}), so "
                   f"{verdict}.")
        dest = attention.weights[:, attention.roles == ROLE_DESTINATION].sum(axis=1)     # (T,)
        peak = max(where, key=lambda i: dest[i])
        out.append(f"At '{attention.tokens[peak]}' the destination holds {float(dest[peak]):.0%} of the attention.")
        numbers["bin"] = {"share": b.share, "per_region": b.per_region, "most_per_region": winner}
    else:
        out.append("The sentence names no bin, so there is no bin word to read the attention of.")
    successes = sum(p.is_success is True for p in picks)
    failure = next((p for p in picks if p.kind == "failure"), None)
    tail = ""
    if failure is not None:
        what = CATEGORY_NAMES.get(failure.error, "wrong or missing destination")
        tail = f" The failure panel is an error by the project's checker: {what}" + (
            f" ({failure.error})." if failure.error in CATEGORY_NAMES else ".")
    elif any(p.kind == LOWEST for p in picks):
        tail = (" The error checker finds no error in any test sample, so the last panel is the lowest-CIDEr-D "
                "sample, not a failure.")
    out.append(f"{successes} of the {len(picks)} picked examples are successes by the stated rule (no error by the "
               f"checker and at least the median per-sample CIDEr-D).{tail}")
    numbers["successes"] = successes
    return Takeaways(out, numbers=numbers)

"""The look-alike panel of notebook 05: which look-alike test target to show with two runs' sentences.

The qualitative figure shows a variant naming a look-alike target uniquely, with the faithful CRT's sentence
beside it. The target is chosen by the rule of :func:`lookalike_comparison`, not
by eye; :func:`crt_core.report.figures.attention_viz.qualitative_figure` draws it and
:func:`crt_core.report.figures.figure_captions.lookalike_caption` counts what each run singles out.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from crt_core.data.records import Scene
from crt_core.report.figures import attention_viz as av
from crt_core.report.figures.attention_viz import Pick


@dataclass
class LookalikeComparison:
    """Two runs' sentences for the look-alike test targets, and the target the look-alike panel shows."""

    pick: Pick | None         # None: neither run singles out any look-alike target
    targets: int              # look-alike test targets (the synthetic metadata's ``ambiguous``)
    ours_only: int            # singled out by the first run's sentence, not by the second's
    theirs_only: int          # by the second's, not the first's
    both: int


def lookalike_comparison(ours: Mapping[str, dict[str, Any]], theirs: Mapping[str, dict[str, Any]],
                         scenes: Sequence[Scene]) -> LookalikeComparison:
    """The look-alike panel's rule (it shows a variant naming a look-alike target uniquely, with the faithful
    CRT's sentence beside it): among the look-alike test targets whose ``ours`` sentence singles the
    target out (:func:`crt_core.evaluation.identification.identifies_target`) and whose ``theirs`` sentence does not, the one with
    the highest per-sample CIDEr-D of ``ours``; failing that, one both single out; failing that, None. ``ours``
    and ``theirs``: :func:`crt_core.report.figures.attention_viz.load_predictions` rows of two runs on the same test split."""
    if set(ours) != set(theirs):
        raise ValueError(f"lookalike_comparison: the runs predict different (image, object) keys "
                         f"({len(set(ours) ^ set(theirs))} differ)")
    mine, other = av.verdicts(ours, scenes), {v.key: v for v in av.verdicts(theirs, scenes)}
    look = [v for v in mine if v.ambiguous and v.identifies is not None]
    only = [v for v in look if v.identifies and not other[v.key].identifies]
    both = [v for v in look if v.identifies and other[v.key].identifies]
    theirs_only = sum(1 for v in look if not v.identifies and other[v.key].identifies)
    pool, kind = (only, "look-alike, singled out by this run only") if only else (both, "look-alike, singled out by both")
    pick = None
    if pool:
        chosen = max(pool, key=lambda v: (v.cider, v.key))
        ranked = sorted(mine, key=lambda v: (-v.cider, v.key))
        rank = next(r + 1 for r, v in enumerate(ranked) if v.key == chosen.key)
        pick = Pick(chosen.key, kind, True, f"{kind}: per-sample CIDEr-D rank {rank:,} of {len(ranked):,}",
                    chosen.cider, chosen.dest_gold, chosen.dest_parsed, rank, len(ranked))
    return LookalikeComparison(pick, len(look), len(only), theirs_only, len(both))

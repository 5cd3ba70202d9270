"""Statistics of a human rating study that respect its design: raters × items × systems, every rater rating
every system's sentence of every item (the paper's MOS, section V-C: 5 subjects, 50 items, 3 systems).

Ratings of one item are not independent (they share the item's scene and difficulty), nor are one rater's (each
rater has a personal scale). So the unit of every interval and test here is the **item**:

- :func:`item_means` averages each (item, system) over its raters;
- :func:`system_summary` gives, per system, the mean and sample std of all ratings (the paper's "3.8 ± 1.2")
  and a percentile bootstrap interval of the mean that resamples **items** (each drawn item brings all its
  ratings), by :func:`crt_core.evaluation.bootstrap.image_draw_counts`;
- :func:`paired_item_test` compares two systems on the per-item mean differences: the two-sided Wilcoxon
  signed-rank test over items, the matched-pairs rank-biserial correlation (Kerby 2014) and a bootstrap interval
  of the mean difference over items. Treating each rater × item pair as its own observation would count one
  item's five ratings as five independent pieces of evidence and make p far too small;
- :func:`rater_agreement` is Krippendorff's alpha (ordinal, as the 1-5 scale is) over raters × rated sentences,
  from the ``krippendorff`` package (Castro 2017), which reproduces Krippendorff's own worked example (2011:
  nominal 0.743, ordinal 0.815, interval 0.849; pinned in the tests).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import krippendorff
import numpy as np
import pandas as pd
from scipy import stats

from crt_core.evaluation.bootstrap import image_draw_counts
from crt_core.stage_timing import BOOTSTRAP, stage

N_BOOT = 2000
LEVEL = 0.95


def item_means(ratings: pd.DataFrame) -> pd.DataFrame:
    """(items, systems): the mean rating of each item's sentence of each system over its raters. ``ratings``
    has columns ``item_id``, ``system``, ``rating`` (NaN rows are left out)."""
    rated = ratings[ratings["rating"].notna()]
    return rated.pivot_table(index="item_id", columns="system", values="rating", aggfunc="mean").sort_index()


@stage(BOOTSTRAP)
def mean_interval(values: np.ndarray, n_boot: int = N_BOOT, level: float = LEVEL, seed: int = 0
                  ) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per item), resampling items."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return float("nan"), float("nan")
    boot = image_draw_counts(len(v), n_boot, seed) @ v / len(v)          # (n_boot,)
    tail = (1 - level) / 2
    return float(np.quantile(boot, tail)), float(np.quantile(boot, 1 - tail))


def system_summary(ratings: pd.DataFrame, systems: Sequence[str], n_boot: int = N_BOOT, seed: int = 0
                   ) -> dict[str, dict[str, Any]]:
    """Per system present: ``mean`` and ``std`` (ddof 1) of all its ratings, ``n`` ratings, ``items`` and
    ``low`` / ``high``, the bootstrap interval over items of the mean of the item means (equal to ``mean``
    when every rater rated every item, which the study import enforces)."""
    means = item_means(ratings)
    rated = ratings[ratings["rating"].notna()]
    out: dict[str, dict[str, Any]] = {}
    for system in systems:
        vals = rated.loc[rated["system"] == system, "rating"].to_numpy(dtype=float)
        if not len(vals):
            continue
        per_item = means[system].dropna().to_numpy() if system in means else np.array([])
        low, high = mean_interval(per_item, n_boot, seed=seed)
        out[system] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)) if len(vals) > 1 else float("nan"),
                       "n": int(len(vals)), "items": int(len(per_item)), "item_mean": float(per_item.mean()),
                       "low": low, "high": high}
    return out


def rank_biserial(differences: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of paired differences (zeros dropped); NaN with no non-zero."""
    d = np.asarray(differences, dtype=float)
    d = d[d != 0]
    if len(d) == 0:
        return float("nan")
    ranks = stats.rankdata(np.abs(d))
    w_plus, w_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((w_plus - w_minus) / (w_plus + w_minus))


def paired_item_test(means: pd.DataFrame, a: str, b: str, n_boot: int = N_BOOT, seed: int = 0) -> dict[str, Any]:
    """System ``a`` against ``b`` over the items both were rated on (``means`` from :func:`item_means`): the
    two-sided Wilcoxon signed-rank test of the per-item mean differences a − b ("wilcox" rule: zero differences
    dropped), its rank-biserial effect size, and the mean difference with its bootstrap interval over items."""
    out: dict[str, Any] = {"name": f"Wilcoxon signed-rank (two-sided) over items, on the per-item mean "
                                   f"ratings (over raters) of {a.upper()} minus {b.upper()}",
                           "unit": "item", "effect_size_name": "rank-biserial r"}
    if not {a, b} <= set(means.columns):
        out.update(n_pairs=0, n_nonzero=0, p=float("nan"), statistic=float("nan"), effect_size=float("nan"),
                   mean_difference=float("nan"), low=float("nan"), high=float("nan"),
                   note=f"no item has both a {a} and a {b} rating")
        return out
    pairs = means[[a, b]].dropna()
    diff = (pairs[a] - pairs[b]).to_numpy(dtype=float)                     # (items,)
    low, high = mean_interval(diff, n_boot, seed=seed)
    out.update(n_pairs=int(len(diff)), n_nonzero=int((diff != 0).sum()), effect_size=rank_biserial(diff),
               mean_difference=float(diff.mean()) if len(diff) else float("nan"), low=low, high=high)
    if out["n_nonzero"] == 0:
        out.update(statistic=float("nan"), p=float("nan"), note="no non-zero differences: the test is undefined")
        return out
    res = stats.wilcoxon(diff, zero_method="wilcox", alternative="two-sided")
    out.update(statistic=float(res.statistic), p=float(res.pvalue))
    return out


def rater_agreement(ratings: pd.DataFrame, unit: str = "row_id", level: str = "ordinal") -> dict[str, Any]:
    """Krippendorff's alpha over raters (rows of the reliability matrix) × rated sentences (``unit``, columns);
    a sentence one rater skipped is a missing value. ``{"name", "alpha", "raters", "units", "note"?}``; alpha
    is NaN, with the reason, for fewer than two raters or when every rating is the same value."""
    rated = ratings[ratings["rating"].notna()]
    matrix = rated.pivot_table(index="rater", columns=unit, values="rating", aggfunc="first")  # (raters, units)
    out: dict[str, Any] = {"name": f"Krippendorff's alpha ({level})", "raters": int(matrix.shape[0]),
                           "units": int(matrix.shape[1])}
    if matrix.shape[0] < 2:
        out.update(alpha=float("nan"), note="agreement needs at least two raters")
    elif rated["rating"].nunique() < 2:
        out.update(alpha=float("nan"), note="every rating is the same value: agreement is undefined")
    else:
        out["alpha"] = float(krippendorff.alpha(reliability_data=matrix.to_numpy(dtype=float),
                                                level_of_measurement=level))
    return out

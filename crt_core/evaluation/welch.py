"""Welch's t-test from reported summary statistics: does a paper's own mean ± std over its runs separate two
rows of its table?

The paper reports each cell of Tables II and III as the mean ± std of 5 runs. Those numbers alone decide whether
the paper's *own* evidence separates two rows, which the claims table (:mod:`crt_core.report.tables.claims`) states
beside our bootstrap verdict: a claim that is "not shown" here may be one the paper did not show either.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats


@dataclass(frozen=True)
class WelchResult:
    t: float            # Welch's t of a − b
    df: float           # Welch–Satterthwaite degrees of freedom
    p: float            # two-sided p-value of t under Student's t with df degrees of freedom


def welch_t(mean_a: float, std_a: float, n_a: int, mean_b: float, std_b: float, n_b: int) -> WelchResult:
    """Welch's unequal-variance t-test of mean_a − mean_b from means, sample stds and run counts.

    With standard errors s_a² / n_a and s_b² / n_b::

        t  = (mean_a − mean_b) / sqrt(s_a²/n_a + s_b²/n_b)
        df = (s_a²/n_a + s_b²/n_b)² / ((s_a²/n_a)² / (n_a − 1) + (s_b²/n_b)² / (n_b − 1))     (Welch–Satterthwaite)
        p  = 2 · P(T_df > |t|)

    Example (the paper's Table III, CIDEr-D, (g) 96.6 ± 12.0 against (f) 92.1 ± 6.1, 5 runs each):
    t = 4.5 / sqrt(28.8 + 7.442) = 0.747, df = 5.93, p = 0.48.

    ValueError when a count is below 2, a std is negative or not finite, or both stds are 0 (t undefined).
    """
    for name, n in (("n_a", n_a), ("n_b", n_b)):
        if int(n) != n or n < 2:
            raise ValueError(f"welch_t: {name} must be an integer >= 2 (a std needs two runs), got {n!r}")
    for name, v in (("mean_a", mean_a), ("mean_b", mean_b), ("std_a", std_a), ("std_b", std_b)):
        if not math.isfinite(v):
            raise ValueError(f"welch_t: {name} must be finite, got {v!r}")
    if std_a < 0 or std_b < 0:
        raise ValueError(f"welch_t: a std must be >= 0, got {std_a!r} and {std_b!r}")
    va, vb = std_a ** 2 / n_a, std_b ** 2 / n_b                      # squared standard errors
    if va + vb == 0:
        raise ValueError("welch_t: both stds are 0, so t is undefined")
    t = (mean_a - mean_b) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va ** 2 / (n_a - 1) + vb ** 2 / (n_b - 1))
    return WelchResult(t=t, df=df, p=float(2.0 * stats.t.sf(abs(t), df)))

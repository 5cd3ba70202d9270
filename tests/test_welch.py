"""Welch's t from reported means ± std (crt_core.evaluation.welch) and the claims table's column built on it."""
import math

import pytest
from scipy import stats

from crt_core.evaluation.welch import welch_t


def test_hand_computed_case():
    # 10 ± 2 over 5 runs against 7 ± 1 over 4: standard errors² 4/5 = 0.8 and 1/4 = 0.25, sum 1.05
    res = welch_t(10.0, 2.0, 5, 7.0, 1.0, 4)
    assert res.t == pytest.approx(3.0 / math.sqrt(1.05))                                  # 2.928
    assert res.df == pytest.approx(1.05 ** 2 / (0.8 ** 2 / 4 + 0.25 ** 2 / 3))            # 6.097
    assert res.p == pytest.approx(2 * stats.t.sf(3.0 / math.sqrt(1.05), res.df))
    ref = stats.ttest_ind_from_stats(10.0, 2.0, 5, 7.0, 1.0, 4, equal_var=False)          # scipy's own Welch
    assert res.t == pytest.approx(ref.statistic) and res.p == pytest.approx(ref.pvalue)


def test_the_papers_g_minus_f_on_cider_is_not_separated():
    # Table III CIDEr-D: (g) 96.6 ± 12.0, (f) 92.1 ± 6.1, 5 runs each (the docstring's example)
    res = welch_t(96.6, 12.0, 5, 92.1, 6.1, 5)
    assert res.t == pytest.approx(0.7475, abs=1e-3) and res.df == pytest.approx(5.94, abs=0.01)
    assert res.p == pytest.approx(0.48, abs=0.01)
    assert welch_t(92.1, 6.1, 5, 96.6, 12.0, 5).t == pytest.approx(-res.t)                # antisymmetric


@pytest.mark.parametrize("args, match", [
    ((1.0, 1.0, 1, 0.0, 1.0, 5), "n_a must be an integer >= 2"),
    ((1.0, 1.0, 5, 0.0, 1.0, 2.5), "n_b must be an integer >= 2"),
    ((1.0, -1.0, 5, 0.0, 1.0, 5), "std must be >= 0"),
    ((1.0, float("nan"), 5, 0.0, 1.0, 5), "std_a must be finite"),
    ((1.0, 0.0, 5, 0.0, 0.0, 5), "both stds are 0"),
])
def test_bad_inputs_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        welch_t(*args)

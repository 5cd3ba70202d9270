"""The statistics of a rating study (crt_core.evaluation.rating_study) and a simulated 5-rater MOS study imported
end to end: known effects in, the expected ordering, intervals and agreement out; one rater gives the warning."""
import json

import numpy as np
import pandas as pd
import pytest

from crt_core.evaluation.rating_study import (item_means, mean_interval, paired_item_test, rank_biserial,
                                              rater_agreement, system_summary)
from crt_core.report.human.human_import import import_study
from crt_core.report.human.human_pages import build_mos_study
from crt_core.report.human.human_simulation import simulate_mos_sheets

from test_human_pages import _make_run


def _long(matrix: list[list[float]]) -> pd.DataFrame:
    """A raters × units matrix (NaN = not rated) as the long ratings table."""
    rows = [{"rater": f"c{r}", "row_id": f"u{u}", "rating": v}
            for r, line in enumerate(matrix) for u, v in enumerate(line) if not np.isnan(v)]
    return pd.DataFrame(rows)


def test_krippendorffs_alpha_reproduces_his_worked_example():
    """Krippendorff (2011), "Computing Krippendorff's alpha-reliability": 4 observers, 12 units, values 1-5 with
    missing data; his results: nominal 0.743, ordinal 0.815, interval 0.849."""
    n = np.nan
    data = [[1, 2, 3, 3, 2, 1, 4, 1, 2, n, n, n], [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, n, 3],
            [n, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, n], [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, n]]
    ratings = _long(data)
    for level, expected in (("nominal", 0.743), ("ordinal", 0.815), ("interval", 0.849)):
        got = rater_agreement(ratings, level=level)
        assert got["alpha"] == pytest.approx(expected, abs=5e-4), level
        assert got["raters"] == 4 and got["units"] == 12
    one = rater_agreement(ratings[ratings["rater"] == "c0"])
    assert np.isnan(one["alpha"]) and "two raters" in one["note"]


def test_the_test_runs_over_items_not_rater_item_pairs():
    """Five raters agreeing on six items: six paired observations, not thirty. A rater × item test would count
    each item five times and give a far smaller p."""
    items = [f"i{k}" for k in range(6)]
    diffs = [1, 1, 2, 1, -1, 1]                 # CRT − ABEN per item, the same for every rater
    rows = []
    for r in range(5):
        for k, item in enumerate(items):
            rows += [{"rater": f"r{r}", "item_id": item, "system": "aben", "rating": 2.0},
                     {"rater": f"r{r}", "item_id": item, "system": "crt", "rating": 2.0 + diffs[k]}]
    ratings = pd.DataFrame(rows)
    means = item_means(ratings)
    assert means.shape == (6, 2)
    test = paired_item_test(means, "crt", "aben")
    assert test["unit"] == "item" and test["n_pairs"] == 6 and test["mean_difference"] == pytest.approx(5 / 6)
    from scipy import stats
    naive = stats.wilcoxon(np.repeat(diffs, 5)).pvalue
    assert test["p"] > 5 * naive
    assert test["low"] <= test["mean_difference"] <= test["high"]
    assert test["effect_size"] == pytest.approx(rank_biserial(np.array(diffs)))


def test_interval_over_items_and_summary():
    values = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 3.0, 2.0, 4.0])
    low, high = mean_interval(values)
    assert low < values.mean() < high and 1 <= low and high <= 5
    assert np.isnan(mean_interval(np.array([3.0]))[0])
    ratings = pd.DataFrame({"rater": ["a", "b", "a", "b"], "item_id": ["i1", "i1", "i2", "i2"],
                            "system": ["crt"] * 4, "rating": [1.0, 3.0, 4.0, 4.0]})
    s = system_summary(ratings, ["crt", "aben"])["crt"]
    assert s["mean"] == pytest.approx(3.0) and s["n"] == 4 and s["items"] == 2
    assert s["std"] == pytest.approx(np.std([1, 3, 4, 4], ddof=1)) and s["low"] == pytest.approx(2.0)
    assert s["high"] == pytest.approx(4.0)


@pytest.fixture(scope="module")
def study(tmp_path_factory, smoke_dataset):
    root = tmp_path_factory.mktemp("sim")
    runs = [_make_run(root / "runs", m, smoke_dataset) for m in ("aben", "crt")]
    out = root / "study"
    build_mos_study(runs, out, n=20, seed=3)
    return out


def test_a_simulated_five_rater_study_recovers_its_effects(study, tmp_path):
    truth = {"reference": 4.0, "crt": 3.0, "aben": 1.6}
    sheets = simulate_mos_sheets(study, tmp_path, n_raters=5, system_means=truth, seed=7)
    res = import_study(sheets, study_dir=study)
    assert res["warnings"] == []
    a = res["analysis"]
    s = a["systems"]
    assert s["reference"]["mean"] > s["crt"]["mean"] > s["aben"]["mean"]
    for system, mean in truth.items():
        assert abs(s[system]["mean"] - mean) < 0.5, system
        assert s[system]["low"] <= s[system]["item_mean"] <= s[system]["high"]
        assert s[system]["n"] == 100 and s[system]["items"] == 20
    assert a["test"]["n_pairs"] == 20 and a["test"]["p"] < 0.01 and a["test"]["effect_size"] > 0.8
    assert a["test"]["low"] > 0                            # CRT above ABEN, beyond chance over items
    alpha = a["agreement"]["alpha"]
    assert 0.5 < alpha < 1.0 and a["agreement"]["raters"] == 5
    md = res["markdown"]
    assert "rater agreement (α)" in md and f"{alpha:.2f}" in md and "over items" in md
    # the footer describes the study itself: its id, its two runs, its items and the imported raters
    study_id = json.loads((study / "study.json").read_text())["id"]
    assert f"- study: {study_id} (mos" in md and "smoke_aben_g_s0 (aben, condition g, seed 0)" in md
    assert "- items: 20 items × 3 sentences = 60 rated rows" in md and "- raters: 5: sim1, sim2" in md
    assert "- seeds:" not in md


def test_raters_who_ignore_the_items_agree_about_nothing(study, tmp_path):
    """No item effect and large noise: the systems still differ, but alpha is far below the consistent study's."""
    sheets = simulate_mos_sheets(study, tmp_path, n_raters=5, system_means={"reference": 3, "crt": 3, "aben": 3},
                                 item_sd=0.0, noise_sd=1.5, seed=1)
    a = import_study(sheets, study_dir=study, replace=True)["analysis"]
    assert abs(a["agreement"]["alpha"]) < 0.2
    assert a["test"]["p"] > 0.01


def test_a_one_rater_study_warns(study, tmp_path):
    sheets = simulate_mos_sheets(study, tmp_path, n_raters=1, seed=2)
    res = import_study(sheets, study_dir=study, replace=True)
    assert res["warnings"] and "only 1 rater(s); the paper's MOS had 5" in res["warnings"][0]
    assert np.isnan(res["analysis"]["agreement"]["alpha"])
    assert "at least two raters" in res["markdown"]

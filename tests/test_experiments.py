import json

import numpy as np
import pytest

from crt_core.config import ABLATIONS, METHODS, get_profile
from crt_core.experiments.grid import RunSpec, grid, is_finished, parse_shard, take_shard
from crt_core.experiments.results import aggregate, format_mean_std, load_results
from crt_core.evaluation.bootstrap import bootstrap_ci


def test_grid_is_the_papers_tables_with_shared_condition_g():
    p = get_profile("default")
    specs = grid(p)
    assert len(specs) == (len(METHODS) + len(ABLATIONS) - 1) * len(p.seeds)
    assert len({s.run_id(p.name) for s in specs}) == len(specs)
    assert {s.method for s in specs if s.condition != "g"} == {"crt"}
    assert RunSpec("crt", "c", 0).streams == ("target",)


def test_shards_partition_the_grid():
    specs = grid(get_profile("default"))
    parts = [take_shard(specs, i, 4) for i in range(1, 5)]
    assert sorted(sum(parts, []), key=repr) == sorted(specs, key=repr)
    assert parse_shard("2/4") == (2, 4)
    for bad in ("0/4", "5/4", "x"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard(bad)


def _run(root, run_id, method, condition, seed, metrics, listener=None, checkpoint=True):
    d = root / run_id
    d.mkdir(parents=True)
    (d / "run.json").write_text(json.dumps({"profile": "t", "method": method, "condition": condition, "seed": seed}))
    (d / "metrics.json").write_text(json.dumps(metrics))
    if listener is not None:
        (d / "listener.json").write_text(json.dumps(listener))
    if checkpoint:
        (d / "best.pt").write_bytes(b"x")
    return d


def test_load_and_aggregate_with_missing_spice(tmp_path):
    _run(tmp_path, "a", "crt", "g", 0, {"CIDEr-D": 100.0, "SPICE": None, "spice_status": "jars missing"},
         listener={"listener_target_accuracy": 60.0, "n": 3})
    _run(tmp_path, "b", "crt", "g", 1, {"CIDEr-D": 110.0, "SPICE": None, "spice_status": "jars missing"})
    d = _run(tmp_path, "c", "sat", "g", 0, {"CIDEr-D": 30.0, "SPICE": None}, checkpoint=False)
    assert not is_finished(d), "metrics without a checkpoint (a fresh clone) is not finished"
    df = load_results(tmp_path, "t")
    assert len(df) == 3 and df.loc[df.run_id == "a", "listener_target_accuracy"].item() == 60.0
    assert df.loc[df.run_id == "a", "spice_status"].item() == "jars missing"
    agg = aggregate(df, ("CIDEr-D", "SPICE"), by=("method",)).set_index("method")
    assert agg.loc["crt", "CIDEr-D mean"] == pytest.approx(105.0)
    assert agg.loc["crt", "CIDEr-D std"] == pytest.approx(np.std([100.0, 110.0], ddof=1))
    assert np.isnan(agg.loc["crt", "SPICE mean"]) and np.isnan(agg.loc["sat", "CIDEr-D std"])
    table = format_mean_std(agg.reset_index(), ("CIDEr-D", "SPICE"))
    assert table.loc["crt", "CIDEr-D"] == "105.0 ± 7.1" and table.loc["crt", "SPICE"] == "n/a"
    assert table.loc["sat", "CIDEr-D"] == "30.0"


def test_bootstrap_ci_brackets_the_mean_and_ignores_nan():
    lo, hi = bootstrap_ci(np.array([1.0, 2.0, 3.0, float("nan")]))
    assert lo <= 2.0 <= hi
    assert all(np.isnan(bootstrap_ci(np.array([float("nan")]))))


def test_load_results_names_a_run_without_run_json(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "metrics.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="run.json"):
        load_results(tmp_path)


def test_load_predictions_names_file_line_and_field(tmp_path):
    from crt_core.evaluation.predictions import PredictionsError, load_predictions

    good = {"key": "1.png#0", "dest_box": "tl", "prediction": "move it", "references": ["move it"]}
    path = tmp_path / "predictions.jsonl"
    path.write_text(json.dumps(good) + "\n" + json.dumps({**good, "key": "1.png"}) + "\n")
    with pytest.raises(PredictionsError, match=r"predictions.jsonl: line 2: field 'key'"):
        load_predictions(path)
    path.write_text(json.dumps({k: v for k, v in good.items() if k != "references"}) + "\n")
    assert load_predictions(path, required=("prediction",))["1.png#0"]["prediction"] == "move it"
    with pytest.raises(PredictionsError, match=r"line 1: field 'references' is missing"):
        load_predictions(path)

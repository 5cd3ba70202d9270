"""Two worker processes train a grid to the same results as one process (crt_core.experiments.parallel_runs)."""
import dataclasses
import json

import pytest

from crt_core.config import get_profile
from crt_core.experiments.grid import RunSpec, run_grid
from crt_core.experiments.parallel_runs import expected_cost

KEYS = ("BLEU4", "ROUGE-L", "CIDEr-D", "best_step", "stop_reason", "validations")


def _profile(smoke_dataset, tmp_path, workers):
    p = get_profile("smoke")
    return dataclasses.replace(
        p, data=dataclasses.replace(p.data, data_root=str(smoke_dataset)),
        features=dataclasses.replace(p.features, cache_dir=str(tmp_path / "features")),
        train=dataclasses.replace(p.train, epochs={**p.train.epochs, "crt": 1, "ort": 1}, threads=1,
                                  parallel_runs=workers))


def test_two_workers_write_the_same_runs_as_one(smoke_dataset, tmp_path):
    specs = [RunSpec("crt", "g", 0), RunSpec("ort", "g", 0)]
    results = {}
    for workers in (1, 2):
        out = tmp_path / f"runs{workers}"
        df = run_grid(_profile(smoke_dataset, tmp_path, workers), specs, results_dir=out, progress=False)
        assert len(df) == len(specs)
        results[workers] = {d.name: {k: json.loads((d / "metrics.json").read_text()).get(k) for k in KEYS}
                            for d in out.iterdir()}
        results[workers]["predictions"] = {d.name: (d / "predictions.jsonl").read_text() for d in out.iterdir()}
    assert results[1] == results[2]


def test_a_failing_run_is_raised_after_the_others_finish(smoke_dataset, tmp_path):
    p = _profile(smoke_dataset, tmp_path, 2)
    bad = tmp_path / "runs"
    (bad / RunSpec("crt", "b", 0).run_id(p.name)).mkdir(parents=True)
    (bad / RunSpec("crt", "b", 0).run_id(p.name) / "last.pt").write_text("not a checkpoint")
    with pytest.raises(Exception):
        run_grid(p, [RunSpec("crt", "b", 0), RunSpec("crt", "g", 0)], results_dir=bad, progress=False)
    assert (bad / RunSpec("crt", "g", 0).run_id(p.name) / "metrics.json").is_file(), "the good run finished"


def test_longest_runs_first():
    p = get_profile("default")
    assert expected_cost(p, RunSpec("aben", "g", 0)) > expected_cost(p, RunSpec("crt", "g", 0)) \
        > expected_cost(p, RunSpec("ort", "g", 0))
    assert expected_cost(p, RunSpec("crt", "g", 0, "best")) == expected_cost(p, RunSpec("crt", "g", 0))   # one rule

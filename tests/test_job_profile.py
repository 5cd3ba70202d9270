"""The main job's profile (crt_core.jobs.job_profile): a grid run writes its stage record, the job adds up the run
folders and the notebooks' process records, and the table renders a hand-made record, the time in no stage
included. Injected durations only: no timing assertions."""
import json
import os
import time
from datetime import datetime, timezone
from types import SimpleNamespace

import nbformat
import pytest

from crt_core import stage_timing
from crt_core.config import get_profile
from crt_core.experiments import grid
from crt_core.jobs import job_profile, job_timing
from crt_core.jobs.reproduce import execute_notebook


def _write(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj), encoding="utf-8")


def _run_folder(results, run_id, finished_unix, stages, seconds, profile="p"):
    folder = results / run_id
    _write(folder / "run.json", {"profile": profile})
    _write(folder / "metrics.json", {})
    _write(folder / stage_timing.RUN_STAGE_FILE,
           stage_timing.stage_record(stages, {k: 1 for k in stages}, seconds, run_id=run_id,
                                     finished_unix=finished_unix))
    return folder


# ------------------------------------------------------------------------------------------------ the run's record

def test_a_grid_run_writes_its_stage_record_before_its_metrics(tmp_path, monkeypatch):
    def fake_train_run(profile, method, streams, seed, run_dir, data=None, options=None):
        with stage_timing.stage(stage_timing.TRAINING_STEPS):
            with stage_timing.stage(stage_timing.CHECKPOINTS):
                pass
        return {"best_epoch": 1.0, "stop_reason": "epoch_cap"}

    def fake_evaluate_run(run_dir, split, data=None, score_fn=None, write=True):
        with stage_timing.stage(stage_timing.BEAM_SEARCH):
            pass
        return {"predictions": {}, "metrics": {"CIDEr-D": 1.0}, "samples": 0, "spice_status": "n/a",
                "decode": {}, "step": 1}

    monkeypatch.setattr(grid, "train_run", fake_train_run)
    monkeypatch.setattr(grid, "evaluate_run", fake_evaluate_run)
    monkeypatch.setattr(grid, "write_predictions", lambda *a, **k: None)
    monkeypatch.setattr(grid, "output_scores", lambda *a, **k: {})
    monkeypatch.setattr(grid, "collapse_warning", lambda *a, **k: None)
    monkeypatch.setattr(grid, "load_run_model", lambda *a, **k: (None, None, {}))
    monkeypatch.setattr(grid, "run_diagnostics", lambda *a, **k: {})
    with stage_timing.stage("before the run"):       # not the run's: it closed before the run started
        pass
    profile, spec = get_profile("smoke"), grid.RunSpec("crt", "g", 0)
    grid.run_one(profile, spec, tmp_path, SimpleNamespace(test=[]), SimpleNamespace(score=None), progress=False)
    folder = tmp_path / spec.run_id("smoke")
    path = folder / stage_timing.RUN_STAGE_FILE
    record = job_profile.read_stage_file(path, extra=("run_id", "finished_unix"))
    assert record["run_id"] == "smoke_crt_g_s0"
    assert record["calls"] == {"training steps": 1, "checkpoints": 1, "beam search": 1, "run diagnostics": 1}
    assert record["not_in_any_stage"] == pytest.approx(record["seconds"] - sum(record["stages"].values()), abs=2e-3)
    assert path.stat().st_mtime_ns <= (folder / "metrics.json").stat().st_mtime_ns


# ------------------------------------------------------------------------------------------------ adding up

def test_records_add_up_and_what_no_stage_covers_is_the_rest():
    a = stage_timing.stage_record({"training steps": 60.0, "validation": 10.0}, {"training steps": 40,
                                                                                "validation": 2}, 100.0)
    b = stage_timing.stage_record({"training steps": 30.0, "beam search": 5.0}, {"training steps": 20,
                                                                               "beam search": 3}, 50.0)
    total = job_profile.add_records([a, b])
    assert total == {"processes": 2, "process_seconds": 150.0,
                     "stages": {"beam search": 5.0, "training steps": 90.0, "validation": 10.0},
                     "calls": {"beam search": 3, "training steps": 60, "validation": 2}, "not_in_any_stage": 45.0}
    assert job_profile.add_records([]) == {"processes": 0, "process_seconds": 0.0, "stages": {}, "calls": {},
                                           "not_in_any_stage": 0.0}


def test_only_runs_finished_during_the_job_count(tmp_path):
    _run_folder(tmp_path, "p_crt_g_s0", 900.0, {"training steps": 5.0}, 6.0)        # before the job: left out
    _run_folder(tmp_path, "p_crt_g_s1", 1100.0, {"training steps": 7.0}, 9.0)
    _run_folder(tmp_path, "q_crt_g_s0", 1100.0, {"training steps": 1.0}, 1.0, profile="q")   # other profile
    runs = job_profile.runs_finished_since(tmp_path, "p", since_unix=1000.0)
    assert list(runs) == ["p_crt_g_s1"] and runs["p_crt_g_s1"]["stages"] == {"training steps": 7.0}


@pytest.mark.parametrize("content, field", [
    ('{"seconds": 3, "stages": {"validation": "fast"}, "calls": {}, "run_id": "r", "finished_unix": 1}',
     "'stages.validation' is 'fast'"),
    ('{"seconds": 3, "stages": {}, "calls": {}, "run_id": "r"}', "'finished_unix' is missing"),
    ('{"seconds": 3, "stages": {}, "calls": {}, "run_id": "r", "finished_unix": "today"}', "'finished_unix' is"),
    ('{"seconds": 3, "stages": {', "not valid JSON"),
])
def test_a_corrupt_run_record_names_the_file_and_the_field(tmp_path, content, field):
    folder = _run_folder(tmp_path, "p_crt_g_s0", 1100.0, {}, 1.0)
    (folder / stage_timing.RUN_STAGE_FILE).write_text(content, encoding="utf-8")
    with pytest.raises(ValueError, match=str(folder / stage_timing.RUN_STAGE_FILE)) as err:
        job_profile.runs_finished_since(tmp_path, "p", since_unix=1000.0)
    assert field in str(err.value)


def test_a_run_finished_during_the_job_without_a_record_is_an_error(tmp_path):
    folder = _run_folder(tmp_path, "p_crt_g_s0", 1100.0, {}, 1.0)
    (folder / stage_timing.RUN_STAGE_FILE).unlink()
    with pytest.raises(ValueError, match="stage_timing.json: missing, but p_crt_g_s0 finished during this job"):
        job_profile.runs_finished_since(tmp_path, "p", since_unix=time.time() - 60)
    assert job_profile.runs_finished_since(tmp_path, "p", since_unix=time.time() + 60) == {}   # an older run


def _executed(path, start, seconds):
    nb = nbformat.v4.new_notebook()
    iso = lambda t: datetime.fromtimestamp(t, timezone.utc).isoformat()  # noqa: E731
    nb.metadata["papermill"] = {"duration": seconds, "start_time": iso(start), "end_time": iso(start + seconds),
                                "exception": None}
    nbformat.write(nb, path)


def test_the_timing_record_adds_notebooks_runs_and_the_export(tmp_path):
    notebooks, stages, results = tmp_path / "nb", tmp_path / "stages", tmp_path / "runs"
    notebooks.mkdir()
    t0 = 1_000_000.0
    _executed(notebooks / "01_a.ipynb", t0 + 10, 100.0)
    _executed(notebooks / "02_b.ipynb", t0 + 110, 200.0)
    _write(stages / "01_a" / "process-1-1.json",
           stage_timing.stage_record({"feature extraction": 80.0}, {"feature extraction": 1}, 95.0, pid=1))
    _write(stages / "02_b" / "process-2-1.json",                         # the kernel, waiting on its workers
           stage_timing.stage_record({"waiting for worker processes": 150.0}, {"waiting for worker processes": 9},
                                     195.0, pid=2))
    for pid, seconds in ((3, 140.0), (4, 120.0)):                         # two workers, one run each
        _write(stages / "02_b" / f"process-{pid}-1.json",
               stage_timing.stage_record({"training steps": seconds - 30, "beam search": 10.0},
                                         {"training steps": 100, "beam search": 2}, seconds, pid=pid, role="worker"))
    _run_folder(results, "smoke_crt_g_s0", t0 + 250, {"training steps": 100.0, "beam search": 10.0}, 125.0,
                profile="smoke")
    _run_folder(results, "smoke_sat_g_s0", t0 + 280, {"training steps": 80.0, "beam search": 10.0}, 110.0,
                profile="smoke")
    export = stage_timing.stage_record({"checkpoints": 1.0}, {"checkpoints": 1}, 4.0)
    record = job_timing.job_timing(notebooks, "smoke", t0, t0 + 314.0, 0, "abc1234", stage_dir=stages,
                                   results_dir=results, export_stages=export)
    assert record["notebook_stages"]["01_a.ipynb"]["stages"] == {"feature extraction": 80.0}
    assert record["notebook_stages"]["02_b.ipynb"]["processes"] == 3
    assert record["stages"]["process_seconds"] == 95.0 + 195.0 + 140.0 + 120.0 + 4.0
    assert record["stages"]["stages"] == {"beam search": 20.0, "checkpoints": 1.0, "feature extraction": 80.0,
                                          "training steps": 200.0, "waiting for worker processes": 150.0}
    assert record["stages"]["not_in_any_stage"] == pytest.approx(554.0 - 451.0)
    assert {k: r["notebook"] for k, r in record["runs"].items()} == {"smoke_crt_g_s0": "02_b.ipynb",
                                                                     "smoke_sat_g_s0": "02_b.ipynb"}
    assert record["run_stages"]["stages"] == {"beam search": 20.0, "training steps": 180.0}
    assert json.loads(json.dumps(record)) == record                      # it goes into timing.json as it is


# ------------------------------------------------------------------------------------------------ the table

def _hand_made_record():
    return {
        "profile": "p", "commit": "abc1234", "measured_by": "the job itself", "parallel_runs": 2,
        "threads_per_run": 1, "setup_seconds": 20.0, "export_seconds": 5.0, "total_seconds": 325.0,
        "notebooks_seconds": 300.0,
        "machine": {"cpu": "Test CPU", "logical_cores": 2, "torch": "2.13.0", "torch_cpu_capability": "AVX2",
                    "cuda": None},
        "notebooks": {"01_a.ipynb": {"seconds": 100.0}, "02_b.ipynb": {"seconds": 200.0}},
        "notebook_stages": {
            "01_a.ipynb": {"processes": 1, "process_seconds": 95.0, "stages": {"feature extraction": 80.0},
                           "calls": {"feature extraction": 1}, "not_in_any_stage": 15.0},
            "02_b.ipynb": {"processes": 0, "process_seconds": 0.0, "stages": {}, "calls": {}, "not_in_any_stage": 0.0}},
        "export_stages": {"seconds": 4.0, "stages": {"checkpoints": 1.0}, "calls": {"checkpoints": 1}},
        "stages": {"processes": 2, "process_seconds": 400.0, "stages": {"feature extraction": 80.0,
                                                                      "training steps": 200.0, "checkpoints": 1.0},
                   "calls": {"feature extraction": 1, "training steps": 500, "checkpoints": 1},
                   "not_in_any_stage": 119.0},
        "runs": {"p_crt_g_s0": {"notebook": "02_b.ipynb", "seconds": 150.0, "stages": {"training steps": 120.0},
                                "calls": {"training steps": 300}, "not_in_any_stage": 30.0},
                 "p_sat_g_s0": {"notebook": "02_b.ipynb", "seconds": 100.0, "stages": {"training steps": 80.0},
                                "calls": {"training steps": 200}, "not_in_any_stage": 20.0}},
        "run_stages": {"processes": 2, "process_seconds": 250.0, "stages": {"training steps": 200.0},
                       "calls": {"training steps": 500}, "not_in_any_stage": 50.0},
    }


def _rows(table):
    return [[c.text for c in row] for row in table.rows]


def test_the_stage_table_is_sorted_by_time_and_shows_the_time_in_no_stage():
    rows = _rows(job_profile.stage_table(_hand_made_record()))
    assert [r[0] for r in rows] == ["training steps", "feature extraction", "checkpoints", "not in any stage",
                                    "all processes"]
    assert rows[0] == ["training steps", "200.0", "50.0%", "500", "200.0", "0.0"]
    assert rows[3] == ["not in any stage", "119.0", "29.8%", "—", "50.0", "69.0"]       # 400 - 281
    assert rows[4][:2] == ["all processes", "400.0"]


def test_the_notebook_and_run_tables_come_from_the_record():
    record = _hand_made_record()
    notebooks = _rows(job_profile.notebook_table(record))
    assert [r[0] for r in notebooks] == ["setup", "01_a.ipynb", "02_b.ipynb", "model export", "whole job"]
    assert notebooks[1] == ["01_a.ipynb", "100.0", "1", "95.0", "80.0", "15.0", "feature extraction (80.0 s)"]
    assert notebooks[3][1:6] == ["5.0", "1", "4.0", "1.0", "3.0"] and notebooks[4][1] == "325.0"
    runs = _rows(job_profile.run_table(record))
    assert [r[0] for r in runs] == ["p_crt_g_s0", "p_sat_g_s0", "all 2 runs"]           # longest first
    assert runs[0] == ["p_crt_g_s0", "02", "150.0", "120.0", "30.0"] and runs[2][2:] == ["250.0", "200.0", "50.0"]


def test_the_profile_file_says_machine_commit_and_totals(tmp_path):
    path = job_profile.write_profile_table(_hand_made_record(), tmp_path / "paper_tables")
    assert path == tmp_path / "paper_tables" / "p" / "profile.md"
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# Where the main job's time goes (`p`)")
    assert "commit abc1234" in text and "Test CPU, 2 logical cores" in text and "325 s (5.4 min)" in text
    assert "400 process-seconds, 119 of them in no named stage" in text
    assert text.count("**Provenance.**") == 1 and "- job: crt reproduce (the main job)" in text
    assert "| not in any stage | 119.0 |" in text


def test_a_record_without_the_stage_profile_is_refused():
    record = _hand_made_record()
    del record["run_stages"]
    with pytest.raises(ValueError, match="field 'run_stages' is missing"):
        job_profile.profile_markdown(record)


# ------------------------------------------------------------------------------------------------ a real kernel

def test_a_notebook_kernel_writes_its_process_record(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_code_cell('profile = "smoke"'),
        # the second stage ends within FLUSH_SECONDS of the first: only the kernel's exit writes it
        nbformat.v4.new_code_cell("from crt_core.stage_timing import stage\n"
                                  "for _ in range(2):\n    with stage('cell work'):\n        pass")])
    nb.cells[0].metadata["tags"] = ["parameters"]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, tmp_path / "01_x.ipynb")
    before = os.environ.get(stage_timing.RECORD_DIR_ENV)
    (tmp_path / "stages" / "01_x").mkdir(parents=True)
    execute_notebook(tmp_path / "01_x.ipynb", tmp_path / "out.ipynb", "smoke", "python3",
                     stage_dir=tmp_path / "stages" / "01_x")
    assert os.environ.get(stage_timing.RECORD_DIR_ENV) == before             # only the kernel had it
    per = job_profile.notebook_stage_records(tmp_path / "stages", ["01_x.ipynb"])["01_x.ipynb"]
    assert per["processes"] == 1 and per["calls"] == {"cell work": 2}

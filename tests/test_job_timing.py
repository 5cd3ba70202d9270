"""The main job's own timing record (crt_core.jobs.job_timing) and the README paragraph generated from it."""
import json
from datetime import datetime, timezone

import nbformat
import pytest

from crt_core.jobs import job_timing
from crt_core.paths import project_root
from crt_core.report.prose.readme_results import readme_block


def _executed(path, start: float, seconds: float, exception=None):
    nb = nbformat.v4.new_notebook()
    iso = lambda t: datetime.fromtimestamp(t, timezone.utc).isoformat()  # noqa: E731
    nb.metadata["papermill"] = {"duration": seconds, "start_time": iso(start), "end_time": iso(start + seconds),
                                "exception": exception}
    nbformat.write(nb, path)


def _job(tmp_path, durations=(100.0, 50.0), t0=1_000_000.0, setup=30.0):
    start = t0 + setup
    for k, seconds in enumerate(durations, 1):
        _executed(tmp_path / f"0{k}_nb.ipynb", start, seconds)
        start += seconds
    return t0, start          # job start, last notebook's end


def test_record_splits_the_job_into_setup_notebooks_and_export(tmp_path):
    t0, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", job_started=t0, finished=last_end + 5.0, runs_before=0,
                                commit="abc1234")
    assert rec["notebooks_seconds"] == 150.0
    assert rec["setup_seconds"] == 30.0 and rec["export_seconds"] == 5.0 and rec["total_seconds"] == 185.0
    assert list(rec["notebooks"]) == ["01_nb.ipynb", "02_nb.ipynb"]
    assert rec["parallel_runs"] == 2 and rec["threads_per_run"] == 1       # the default profile's setting
    assert rec["machine"]["logical_cores"] >= 1 and rec["machine"]["torch_cpu_capability"]


def test_paragraph_says_within_or_over_the_budget_and_whether_runs_were_reused(tmp_path):
    t0, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", t0, last_end + 5.0, 0, "abc1234")
    text = job_timing.timing_paragraph(rec)
    assert "**3.1 min**" in text and "185 s" in text and "setup 30 s" in text and "01 100 s, 02 50 s" in text
    assert "within the 60-minute budget" in text and "every run trained during the job" in text
    assert "commit abc1234" in text and "2 runs trained at once, 1 thread each" in text
    assert "measured by the job itself" in text

    over = dict(rec, total_seconds=3600.0 + 390.0, runs_finished_before_start=4)
    text = job_timing.timing_paragraph(over)
    assert "**6.5 min over** the 60-minute budget" in text and "4 runs were already finished" in text


def test_the_paragraph_says_whether_setup_built_the_venv_or_found_it(tmp_path):
    import os

    venv = tmp_path / ".venv"
    venv.mkdir()
    assert job_timing.setup_state(tmp_path, 1_000.0) is None                  # no stamp: not known
    (venv / "pyvenv.cfg").write_text("home = x\n")
    (venv / ".setup-done").write_text("")
    os.utime(venv / "pyvenv.cfg", (500.0, 500.0))
    os.utime(venv / ".setup-done", (500.0, 500.0))
    assert job_timing.setup_state(tmp_path, 1_000.0) == "found"
    os.utime(venv / ".setup-done", (1_010.0, 1_010.0))
    assert job_timing.setup_state(tmp_path, 1_000.0) == "reinstalled"
    os.utime(venv / "pyvenv.cfg", (1_005.0, 1_005.0))
    assert job_timing.setup_state(tmp_path, 1_000.0) == "built"
    t0, last_end = _job(tmp_path / "nb" if (tmp_path / "nb").mkdir() is None else tmp_path)
    rec = job_timing.job_timing(tmp_path / "nb", "default", t0, last_end + 5.0, 0, "abc1234")
    for state in ("built", "found"):
        assert f"setup 30 s ({job_timing.SETUP_WORDS[state]})" in job_timing.timing_paragraph(dict(rec, setup_state=state))
    old = {k: v for k, v in rec.items() if k != "setup_state"}                 # a record from before the field
    assert "setup 30 s (whether make setup built the venv or found it was not recorded)" in \
        job_timing.timing_paragraph(old)


def test_without_a_job_start_only_the_notebooks_are_timed(tmp_path):
    _, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", None, last_end, 0, "abc1234")
    assert rec["total_seconds"] is None and rec["setup_seconds"] is None
    text = job_timing.timing_paragraph(rec)
    assert "notebooks of `make paper` took **2.5 min**" in text and "--job-started" in text
    assert "budget" not in text, "no verdict on the budget without the whole job's time"


def test_an_unfinished_notebook_is_an_error_naming_the_file(tmp_path):
    _executed(tmp_path / "01_ok.ipynb", 0.0, 10.0)
    _executed(tmp_path / "02_failed.ipynb", 10.0, 3.0, exception=True)
    with pytest.raises(ValueError, match=r"02_failed\.ipynb.*metadata\.papermill\.duration"):
        job_timing.notebook_durations(tmp_path)
    nbformat.write(nbformat.v4.new_notebook(), tmp_path / "02_failed.ipynb")     # never run by papermill
    with pytest.raises(ValueError, match=r"02_failed\.ipynb"):
        job_timing.notebook_durations(tmp_path)
    raw = json.loads((tmp_path / "01_ok.ipynb").read_text())
    raw["metadata"]["papermill"]["duration"] = float("nan")                   # json writes NaN, nbformat would not
    (tmp_path / "02_failed.ipynb").write_text(json.dumps(raw))                # no NaN reaches the record
    with pytest.raises(ValueError, match=r"02_failed\.ipynb: field 'metadata\.papermill\.duration' is nan"):
        job_timing.notebook_durations(tmp_path)
    _executed(tmp_path / "02_failed.ipynb", 10.0, 3.0)
    nb = nbformat.read(tmp_path / "02_failed.ipynb", as_version=4)
    nb.metadata["papermill"]["start_time"] = "yesterday"
    nbformat.write(nb, tmp_path / "02_failed.ipynb")
    with pytest.raises(ValueError, match=r"02_failed\.ipynb: field 'metadata\.papermill\.start_time' is 'yesterday'"):
        job_timing.notebook_durations(tmp_path)
    (tmp_path / "02_failed.ipynb").write_text("{ torn")
    with pytest.raises(ValueError, match=r"02_failed\.ipynb: not a readable notebook"):
        job_timing.notebook_durations(tmp_path)


def test_the_record_is_written_and_read_back_unchanged(tmp_path):
    t0, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", t0, last_end, 0, "abc1234")
    path = job_timing.write_job_timing(tmp_path, rec)
    assert path == tmp_path / job_timing.TIMING_FILE and json.loads(path.read_text()) == rec


def test_readme_block_is_rewritten_in_place_and_only_there(tmp_path):
    t0, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", t0, last_end, 0, "abc1234")
    readme = tmp_path / "README.md"
    readme.write_text(f"# T\n\nbefore\n{job_timing.BEGIN}\nold typed text\n{job_timing.END}\nafter\n")
    assert job_timing.update_readme_timing(readme, rec) is True
    text = readme.read_text()
    assert "old typed text" not in text and text.startswith("# T\n\nbefore\n") and text.endswith("after\n")
    assert job_timing.update_readme_timing(readme, rec) is False, "a second update changes nothing"
    readme.write_text("# no markers\n")
    with pytest.raises(ValueError, match="README.md: needs the markers <!-- timing:begin -->"):
        job_timing.update_readme_timing(readme, rec)


def test_committed_readme_timing_is_generated_from_the_committed_timing_record():
    """The README's timing sentence is the paragraph of results/notebooks/timing.json, never typed."""
    from crt_core.report.prose.readme_results import readme_block

    readme = project_root() / "README.md"
    if job_timing.BEGIN not in readme.read_text(encoding="utf-8"):
        pytest.fail("README.md has no generated timing block")
    record = json.loads((project_root() / "results" / "notebooks" / job_timing.TIMING_FILE).read_text())
    assert readme_block(readme, job_timing.BEGIN, job_timing.END) == job_timing.timing_paragraph(record)


def test_training_sentence_is_generated_from_the_runs_summary_and_the_machine(tmp_path):
    t0, last_end = _job(tmp_path)
    rec = job_timing.job_timing(tmp_path, "default", t0, last_end, 0, "abc1234")
    rec["machine"] = {"cpu": "Planted CPU", "logical_cores": 7, "torch": "x", "torch_cpu_capability": "AVX9",
                      "cuda": None}
    run = tmp_path / "runs" / "default_crt_g_s0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"steps": 1234, "seconds_this_process": 321.4,
                                                  "seconds_per_step_this_process": 0.26}))
    readme = tmp_path / "README.md"
    readme.write_text(f"{job_timing.BEGIN}\n{job_timing.END}\n\n{job_timing.TRAIN_BEGIN}\nabout a minute\n"
                      f"{job_timing.TRAIN_END}\n")
    assert job_timing.update_readme_timing(readme, rec, results_dir=tmp_path / "runs")
    block = readme_block(readme, job_timing.TRAIN_BEGIN, job_timing.TRAIN_END)
    assert "about a minute" not in block and "1,234 steps in 321 s" in block
    assert "Planted CPU, 7 logical cores, CPU capability AVX9" in block
    assert "Planted CPU" in readme_block(readme, job_timing.BEGIN, job_timing.END)      # the same machine above


def test_committed_readme_training_sentence_is_generated():
    """The "Your own image" training time is the committed run's summary.json on the timing record's machine."""
    readme = project_root() / "README.md"
    record = json.loads((project_root() / "results" / "notebooks" / job_timing.TIMING_FILE).read_text())
    run_id = job_timing.SHIPPED_RUN.format(profile=record["profile"])
    summary = json.loads((project_root() / "results" / "runs" / run_id / "summary.json").read_text())
    assert readme_block(readme, job_timing.TRAIN_BEGIN, job_timing.TRAIN_END) == \
        job_timing.training_sentence(summary, record, run_id)
    text = readme.read_text(encoding="utf-8")
    assert "about a minute" not in text and "AMX CPU" not in text


def test_a_fresh_clone_counts_no_reused_runs_though_the_committed_metrics_are_there(tmp_path):
    """A fresh clone holds each committed run's run.json and metrics.json but no checkpoint, so the grid retrains
    it: such a run is not "already finished", and only a run with its best.pt beside its metrics counts."""
    for name, checkpoint in (("default_crt_g_s0", False), ("default_crt_g_s1", True), ("smoke_crt_g_s0", True)):
        run = tmp_path / name
        run.mkdir()
        (run / "run.json").write_text(json.dumps({"profile": name.split("_")[0]}))
        (run / "metrics.json").write_text("{}")
        if checkpoint:
            (run / "best.pt").write_bytes(b"")
    assert job_timing.finished_runs(tmp_path, "default") == 1
    (tmp_path / "default_crt_g_s1" / "best.pt").unlink()
    assert job_timing.finished_runs(tmp_path, "default") == 0

"""Progress lines with an estimate of the time left (issue 26): the helper with a fake clock, and the estimate
printed by ``crt human mos`` on a tiny study, by the main job's notebook loop (its runner replaced by a fake
that finishes at once) and by a sequential grid (its runs replaced likewise). No assertion on a timing value:
only that the lines are there, count right and say what is left; progress goes to stderr, never stdout."""
import json
import re

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from crt_core.cli import main
from crt_core.config import get_profile
from crt_core.data.loading import load_scenes
from crt_core.data.records import DEST_NAMES, ref_key
from crt_core.experiments import grid as grid_module
from crt_core.experiments import progress
from crt_core.experiments.progress import LoopProgress, format_duration, time_left
from crt_core.jobs import reproduce

LINE = r"{label}: {k} of {n} done \(.*\), .+ elapsed, about .+ left"


class FakeClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_loop_progress_weighs_what_is_left_by_expected_cost():
    clock = FakeClock()
    lines = []
    eta = LoopProgress("job", ["short", "long", "mid"], {"short": 1, "long": 8, "mid": None}, enabled=False,
                       clock=clock)
    assert eta.cost["mid"] == 4.5                         # a missing cost counts as the mean of the known ones
    assert eta.begin(running=["short"]).endswith("about ? left")      # nothing to extrapolate from yet
    clock.now += 10
    lines.append(eta.finished("short", running=["long"]))
    assert lines[-1] == ("job: 1 of 3 done (last: short; running: long), 10 s elapsed, about 2 min 05 s left")
    clock.now += 80
    lines.append(eta.finished("long"))
    assert lines[-1] == "job: 2 of 3 done (last: long), 1 min 30 s elapsed, about 45 s left"
    assert eta.finished("mid").endswith("3 of 3 done (last: mid), 1 min 30 s elapsed, about 0 s left")


def test_seconds_costs_give_an_estimate_before_the_first_item_and_durations_read_well():
    eta = LoopProgress("job", ["a", "b"], {"a": 60, "b": 3600}, enabled=False, seconds=True, clock=FakeClock())
    assert eta.begin() == "job: 0 of 2 done, 0 s elapsed, about 1 h 01 min left"
    assert [format_duration(s) for s in (None, float("nan"), 0.4, 59, 61, 3599, 7322)] == \
        ["?", "?", "0 s", "59 s", "1 min 01 s", "59 min 59 s", "2 h 02 min"]
    assert time_left(10, 0, 5) is None and time_left(10, 2, 0) == 0.0


def _make_run(root, method, data):
    run = root / f"smoke_{method}_g_s0"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"profile": "smoke", "method": method, "condition": "g", "seed": 0}))
    (run / "config.json").write_text(json.dumps({"data_provenance": {"data_dir": str(data)}}))
    lines = [json.dumps({"key": ref_key(s.image_file, i), "dest_box": o.dest_box,
                         "prediction": f"move it to the {DEST_NAMES[o.dest_box]} box", "references": o.instructions})
             for s in load_scenes(data, "validation") for i, o in enumerate(s.objects)]
    (run / "predictions.jsonl").write_text("\n".join(lines) + "\n")
    return run


def test_crt_human_mos_prints_pictures_k_of_n_with_the_time_left(tmp_path, smoke_dataset, monkeypatch, capsys):
    monkeypatch.setattr(progress, "MIN_INTERVAL", 0)        # draw every update, however fast the pictures come
    runs = [_make_run(tmp_path / "runs", m, smoke_dataset) for m in ("aben", "crt")]
    out = tmp_path / "study"
    assert main(["human", "mos", "--run", str(runs[0]), "--run", str(runs[1]), "--out", str(out), "--n", "3"]) == 0
    captured = capsys.readouterr()
    assert re.search(r"crt human mos: pictures: 2 of 3 \[.+ elapsed, about .+ left\]", captured.err), captured.err
    assert "3 of 3" in captured.err
    assert "elapsed" not in captured.out and "wrote the MOS page" in captured.out
    # --quiet: no bar
    assert main(["human", "mos", "--run", str(runs[0]), "--run", str(runs[1]), "--out", str(out), "--n", "3",
                 "--overwrite", "--quiet"]) == 0
    assert "pictures" not in capsys.readouterr().err


def test_the_library_call_of_the_notebooks_prints_no_progress(tmp_path, smoke_dataset, monkeypatch, capfd):
    """Notebook 06 calls build_mos_study without ``progress``: nothing may reach the cell's output."""
    from crt_core.report.human.human_pages import build_mos_study

    monkeypatch.setattr(progress, "MIN_INTERVAL", 0)
    runs = [_make_run(tmp_path / "runs", m, smoke_dataset) for m in ("aben", "crt")]
    build_mos_study(runs, tmp_path / "study", n=2)
    captured = capfd.readouterr()
    assert "pictures" not in captured.err + captured.out and "left" not in captured.err + captured.out


def _fake_notebooks(root, n):
    (root / "notebooks").mkdir()
    (root / "pyproject.toml").write_text('[project]\nname = "crt-core"\n')
    for k in range(1, n + 1):
        note = new_markdown_cell(f"{reproduce.SOURCE_NOTE} The executed copy is elsewhere.")
        nb = new_notebook(cells=[note, new_code_cell("x = 1")])
        nbformat.write(nb, root / "notebooks" / f"0{k}_step.ipynb")


def _instant_runner(ran):
    def execute(nb, target, profile, kernel, stage_dir=None):    # the runner's signature; finishes at once
        ran.append(nb.name)
        nbformat.write(nbformat.read(nb, as_version=4), target)
    return execute


def test_reproduce_prints_k_of_n_notebooks_with_the_time_left(tmp_path, monkeypatch, capsys):
    _fake_notebooks(tmp_path, 5)
    monkeypatch.setenv("CRT_ROOT", str(tmp_path))
    ran = []
    monkeypatch.setattr(reproduce, "execute_notebook", _instant_runner(ran))
    assert reproduce.run_notebooks(profile="smoke", only=["_step"], out_dir="results/notebooks") == 0
    assert ran == [f"0{k}_step.ipynb" for k in range(1, 6)]
    err = capsys.readouterr().err
    assert "crt reproduce: 0 of 5 done (running: 01_step.ipynb), 0 s elapsed, about ? left" in err
    for k in range(1, 6):
        assert re.search(LINE.format(label="crt reproduce", k=k, n=5), err), err
    assert re.search(r"crt reproduce: 2 of 5 done \(last: 02_step.ipynb; running: 03_step.ipynb\), .+ elapsed, "
                     r"about .+ left", err), err


def test_reproduce_estimates_from_the_previous_jobs_timing(tmp_path, monkeypatch, capsys):
    """A timing.json of the same profile gives each notebook's expected share: an estimate before the first ends."""
    _fake_notebooks(tmp_path, 3)
    monkeypatch.setenv("CRT_ROOT", str(tmp_path))
    out = tmp_path / "results" / "notebooks"
    out.mkdir(parents=True)
    seconds = {"01_step.ipynb": 60.0, "02_step.ipynb": 600.0, "03_step.ipynb": 1200.0}
    (out / "timing.json").write_text(json.dumps({"profile": "smoke",
                                                 "notebooks": {k: {"seconds": v} for k, v in seconds.items()}}))
    assert reproduce.expected_seconds(out, "smoke") == seconds
    assert reproduce.expected_seconds(out, "default") == {}            # another profile's times do not count
    monkeypatch.setattr(reproduce, "execute_notebook", _instant_runner([]))
    assert reproduce.run_notebooks(profile="smoke", only=["_step"], out_dir="results/notebooks") == 0
    err = capsys.readouterr().err
    assert "crt reproduce: 0 of 3 done (running: 01_step.ipynb), 0 s elapsed, about 31 min 00 s left" in err
    assert re.search(LINE.format(label="crt reproduce", k=3, n=3), err)


def test_sequential_grid_prints_k_of_n_runs_with_the_time_left(tmp_path, monkeypatch, capsys):
    profile = get_profile("smoke")
    profile.train.parallel_runs = 1
    specs = [grid_module.RunSpec(m, "g", 0) for m in ("crt", "aben", "sat")]
    done = []

    class NoScorer:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(grid_module, "Scorer", NoScorer)
    monkeypatch.setattr(grid_module, "run_one", lambda p, spec, *a, **k: done.append(spec.method))
    grid_module.run_grid(profile, specs, results_dir=tmp_path, data=object(), progress=True)
    assert done == ["crt", "aben", "sat"]
    err = capsys.readouterr().err
    for k in (1, 2, 3):
        assert re.search(LINE.format(label="crt grid", k=k, n=3), err), err
    assert "crt grid: 1 of 3 done (last: smoke_crt_g_s0; running: smoke_aben_g_s0)" in err

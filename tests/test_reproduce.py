import json

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from crt_core.jobs import reproduce


def _note(name):
    """The first cell every source carries (tests/test_notebook_sources.py checks the real ones)."""
    return new_markdown_cell(f"# {name}\n\n{reproduce.SOURCE_NOTE} The executed copy of the main job is "
                             f"[`results/notebooks/{name}`](../results/notebooks/{name}).\n\nMore text.")


def _nb(path, *sources, tag_params=True):
    cells = [new_code_cell(s) for s in sources]
    if tag_params:
        cells[0].metadata["tags"] = ["parameters"]
    nb = new_notebook(cells=[_note(path.name)] + cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def test_runs_in_order_injects_profile_and_stops_at_failing_cell(tmp_path, monkeypatch, capsys):
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "crt-core"\n')
    _nb(tmp_path / "notebooks" / "01_first.ipynb", 'profile = "smoke"', "print('ran', profile)")
    _nb(tmp_path / "notebooks" / "02_broken.ipynb", 'profile = "smoke"', "x = 1", "raise RuntimeError('boom')")
    _nb(tmp_path / "notebooks" / "03_never.ipynb", 'profile = "smoke"', "print('should not run')")
    monkeypatch.setenv("CRT_ROOT", str(tmp_path))
    rc = reproduce.run_notebooks(profile="default", out_dir="results/notebooks")
    assert rc == 1
    out_dir = tmp_path / "results" / "notebooks"
    first = nbformat.read(out_dir / "01_first.ipynb", as_version=4)
    printed = "".join(o.get("text", "") for c in first.cells for o in c.get("outputs", []))
    assert "ran default" in printed
    assert "crt reproduce:" not in printed and "left" not in printed, "progress stays out of the executed copy"
    assert (out_dir / "02_broken.ipynb").exists(), "the partial notebook is kept"
    assert not (out_dir / "03_never.ipynb").exists()
    err = capsys.readouterr().err
    assert "02_broken.ipynb FAILED" in err and "RuntimeError: boom" in err and "cell" in err
    assert "crt reproduce: 1 of 3 done (last: 01_first.ipynb; running: 02_broken.ipynb)" in err


def test_executed_copies_say_what_they_are_and_link_their_source(tmp_path):
    """papermill writes absolute input/output paths into the notebook metadata, and the copy starts with the
    source's note ("This is the source ..."): the main job rewrites both, and the new link resolves from where the
    copy lies. A source without the note is refused, naming the file."""
    import os

    import pytest

    from crt_core.paths import project_root

    source = project_root() / "notebooks" / "01_data_split.ipynb"
    target = tmp_path / "results" / "notebooks" / "01_data_split.ipynb"
    target.parent.mkdir(parents=True)
    nb = new_notebook(cells=[_note(source.name), new_code_cell("x = 1")])
    nb.metadata["papermill"] = {"input_path": str(source),
                                "output_path": str(project_root() / "results" / "notebooks" / source.name)}
    nbformat.write(nb, target)
    reproduce.mark_executed_copy(target, source, "default", "abc1234")
    copy = nbformat.read(target, as_version=4)
    assert copy.metadata["papermill"] == {"input_path": "notebooks/01_data_split.ipynb",
                                          "output_path": "results/notebooks/01_data_split.ipynb"}
    first = copy.cells[0].source
    assert reproduce.SOURCE_NOTE not in first and "kept without outputs" in first
    assert "This is an executed copy" in first and "profile default, commit abc1234" in first
    assert first.startswith("# 01_data_split.ipynb") and first.endswith("More text.")    # the rest is kept
    link = first.split("](", 1)[1].split(")", 1)[0]
    assert (target.parent / link).resolve() == source.resolve() and not os.path.isabs(link)
    assert copy.cells[1].source == "x = 1"

    bare = tmp_path / "bare.ipynb"
    nbformat.write(new_notebook(cells=[new_code_cell("x = 1")]), bare)
    with pytest.raises(ValueError, match="bare.ipynb: cell 0"):
        reproduce.mark_executed_copy(bare, source, "default", "abc1234")


def test_the_whole_job_writes_its_stage_profile_and_table(tmp_path, monkeypatch):
    """The notebooks' kernels write stage records, the export is timed in this process, and the job ends with
    timing.json's stage fields and paper_tables/<profile>/profile.md (the model export is faked here)."""
    from crt_core import stage_timing

    (tmp_path / "notebooks").mkdir()
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "crt-core"\n')
    _nb(tmp_path / "notebooks" / "01_only.ipynb", 'profile = "smoke"',
        "from crt_core.stage_timing import stage\nwith stage('notebook work'):\n    pass")
    monkeypatch.setenv("CRT_ROOT", str(tmp_path))

    def fake_export(profile):
        with stage_timing.stage(stage_timing.CHECKPOINTS):
            pass

    monkeypatch.setattr(reproduce, "export_default_model", fake_export)
    assert reproduce.run_notebooks(profile="smoke", out_dir="results/notebooks") == 0
    record = json.loads((tmp_path / "results" / "notebooks" / "timing.json").read_text())
    assert record["notebook_stages"]["01_only.ipynb"]["calls"] == {"notebook work": 1}
    assert record["export_stages"]["calls"] == {"checkpoints": 1} and record["runs"] == {}
    assert set(record["stages"]["stages"]) == {"notebook work", "checkpoints"}
    table = (tmp_path / "paper_tables" / "smoke" / "profile.md").read_text()
    assert "| notebook work |" in table and "| not in any stage |" in table


def test_a_profile_other_than_default_writes_its_copies_beside_the_committed_ones():
    assert reproduce.notebook_out_dir("default") == "results/notebooks"
    assert reproduce.notebook_out_dir("smoke") == "results/notebooks/smoke"     # a dry run never overwrites them


def test_the_whole_job_restates_each_copys_how_long_line_from_its_own_record(tmp_path, monkeypatch):
    """While a notebook runs it can only read the previous job's timing.json, which this job then replaces: the
    job re-renders each copy's "How long" line from the new record, so no copy names a commit or a time that no
    committed file holds. Other outputs, even one that happens to start the same way, stay as they ran."""
    from crt_core.report.prose.notebook_time import measured_time

    (tmp_path / "notebooks").mkdir()
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "crt-core"\n')
    out_dir = tmp_path / "results" / "notebooks"
    out_dir.mkdir(parents=True)
    stale = {"profile": "smoke", "commit": "old1234", "notebooks": {"01_only.ipynb": {"seconds": 999.0}},
             "machine": {"cpu": "an older machine", "logical_cores": 64}}
    (out_dir / "timing.json").write_text(json.dumps(stale))
    _nb(tmp_path / "notebooks" / "01_only.ipynb", 'profile = "smoke"',
        "from crt_core.report.prose.notebook_time import measured_time\nprint(measured_time('01_only.ipynb'))",
        "print('How long: this line is not a measured time')")
    monkeypatch.setenv("CRT_ROOT", str(tmp_path))
    monkeypatch.setattr(reproduce, "export_default_model", lambda profile: None)
    assert reproduce.run_notebooks(profile="smoke", out_dir="results/notebooks") == 0

    record = json.loads((out_dir / "timing.json").read_text())
    assert record["commit"] != "old1234" and record["notebooks"]["01_only.ipynb"]["seconds"] < 999.0
    copy = nbformat.read(out_dir / "01_only.ipynb", as_version=4)
    texts = ["".join(o.get("text", "")) for c in copy.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert measured_time("01_only.ipynb", out_dir / "timing.json") + "\n" in texts
    assert not any("old1234" in t or "999" in t for t in texts), texts
    assert "How long: this line is not a measured time\n" in texts
    assert abs(copy.metadata["papermill"]["duration"] - record["notebooks"]["01_only.ipynb"]["seconds"]) < 0.1

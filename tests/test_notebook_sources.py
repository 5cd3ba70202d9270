"""notebooks/ holds sources without outputs, each linking its executed copy, all taking the same parameters;
papermill's ``-p data_root`` is honoured (two notebooks run on a copy of the smoke data)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("[0-9][0-9]_*.ipynb"))
PARAMETERS = ("profile", "data_root", "seeds", "device")


def _cells(path: Path) -> list[dict]:
    return json.loads(path.read_text())["cells"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_source_has_no_outputs_and_links_its_executed_copy(path):
    nb = json.loads(path.read_text())
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: code cells {dirty} carry outputs or execution counts (strip them)"
    assert "widgets" not in nb.get("metadata", {}), f"{path.name}: widget state saved"
    assert f"results/notebooks/{path.name}" in "".join(nb["cells"][0]["source"]), \
        f"{path.name}: the first cell must link its executed copy"
    assert not any("NBVAL_CHECK_OUTPUT" in "".join(c["source"]) for c in nb["cells"]), \
        f"{path.name}: NBVAL_CHECK_OUTPUT needs stored outputs; assert in the cell instead"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_takes_the_same_parameters(path):
    params = [c for c in _cells(path) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(params) == 1, f"{path.name}: one papermill parameters cell"
    names = {line.split("=")[0].strip() for line in "".join(params[0]["source"]).splitlines() if "=" in line}
    assert set(PARAMETERS) <= names, f"{path.name}: parameters {sorted(set(PARAMETERS) - names)} missing"
    rest = "".join("".join(c["source"]) for c in _cells(path) if c["cell_type"] == "code")
    assert "notebook_profile(profile, data_root=data_root, seeds=seeds, device=device" in rest, \
        f"{path.name}: the parameters must reach the profile (crt_core.experiments.notebook_params.notebook_profile)"


def test_notebook_profile_applies_the_parameters(tmp_path):
    from crt_core.experiments.notebook_params import notebook_profile

    cfg, overrides = notebook_profile("smoke", data_root=str(tmp_path), seeds=[3, 4], device="cpu")
    assert cfg.data.data_root == str(tmp_path) and tuple(cfg.seeds) == (3, 4) and cfg.train.device == "cpu"
    assert len(overrides) == 3
    default, none = notebook_profile("smoke")
    assert none == [] and default.data.data_root == "data/synthetic-smoke"
    with pytest.raises(ValueError):
        notebook_profile("smoke", seeds=[])


def test_papermill_honours_data_root(tmp_path):
    """Notebooks 01 and 02 under smoke with ``-p data_root`` set to a copy of the smoke data: each reports and
    uses that folder (its split manifest and feature cache appear there), not the profile's."""
    pm = pytest.importorskip("papermill")
    from crt_core.config import get_profile
    from crt_core.data.prepare import ensure_dataset
    from crt_core.paths import resolve

    src = resolve(ensure_dataset(get_profile("smoke").data, progress=False))
    copy = tmp_path / "my-smoke-copy"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("splits*", "features*", "*.pt", "*.npz"))
    for name in ("01_data_split.ipynb", "02_feature_extraction.ipynb"):
        out = tmp_path / name
        pm.execute_notebook(str(REPO / "notebooks" / name), str(out), parameters={"profile": "smoke",
                            "data_root": str(copy)}, kernel_name="python3", cwd=str(REPO / "notebooks"),
                            progress_bar=False, log_output=False)
        text = "".join("".join(o.get("text", "")) for c in _cells(out) for o in c.get("outputs", []))
        assert str(copy) in text, f"{name} did not report the data_root it was given"
        assert str(src) not in text, f"{name} still used the profile's folder"


def _code(name: str) -> str:
    return "".join("".join(c["source"]) for c in _cells(REPO / "notebooks" / name) if c["cell_type"] == "code")


def test_each_notebook_does_its_own_work_and_the_tables_run_last():
    """The error sheet is made in the error-analysis notebook, the listener trained in the augmentation notebook
    that uses it, both before the tables notebook, which runs last and only reads results (issue 12, item 8)."""
    names = [p.name for p in NOTEBOOKS]
    assert names[-1] == "08_paper_tables.ipynb", names
    order = {n.split("_", 1)[1]: k for k, n in enumerate(names)}
    assert order["error_analysis_and_mos.ipynb"] < order["augmentation.ipynb"] < order["paper_tables.ipynb"]
    assert "make_error_sheet(" in _code("06_error_analysis_and_mos.ipynb")
    assert "load_or_train_listener(" in _code("07_augmentation.ipynb") and "listener_table(" in _code("07_augmentation.ipynb")
    tables = _code("08_paper_tables.ipynb")
    hidden = [f for f in ("make_error_sheet", "make_mos_sheet", "listener_table", "load_or_train_listener",
                          "train_listener", "ensure_runs(") if f in tables]
    assert not hidden, f"08_paper_tables trains or labels: {hidden}"
    others = [n for n in names[:-1] if "write_all_tables" in _code(n)]
    assert not others, f"only the tables notebook writes paper_tables/: {others}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_functions_that_read_the_data_get_the_profile_with_its_parameters(path):
    """``-p data_root``/``seeds`` reach every function that loads the dataset: they are given the Profile that
    ``notebook_profile`` returned, not the profile's name (which would reload the profile's own folder)."""
    import re

    code = "".join("".join(c["source"]) for c in _cells(path) if c["cell_type"] == "code")
    bare = re.findall(r"\b(make_error_sheet|make_mos_sheet|prepare_run_data|run_grid)\(profile\b", code)
    assert not bare, f"{path.name}: {sorted(set(bare))} get the profile name instead of the Profile"

"""Named CRT variants (ours): run ids, profiles, grid specs, results labels and their own Table II rows, beside the
faithful CRT and never instead of it."""
import json
from pathlib import Path

import pytest

from crt_core.config import get_profile
from crt_core.experiments.grid import RunSpec, finished_config_mismatch, grid
from crt_core.experiments.results import load_results
from crt_core.experiments.variants import VARIANTS, variant_label, variant_method, variant_profile
from crt_core.model_config import model_field, with_model_fields
from crt_core.report.tables.tables import build_tables


def test_a_variant_is_a_profile_change_with_its_own_run_id():
    profile = get_profile("smoke")
    best = variant_profile(profile, "best")
    assert (best.model.displacement_variant, best.model.crt.position_in_crb, best.model.crt.relations,
            best.model.crt.spatial_plan) == ("signed", True, "learned", True)
    assert variant_profile(profile, "") is profile
    assert profile.model.displacement_variant == "paper" and not profile.model.crt.spatial_plan   # untouched
    assert best.train == profile.train                        # one training rule for the faithful CRT and best
    assert variant_profile(profile, "signed").train.epochs == profile.train.epochs
    averaged = variant_profile(profile, "best_averaged")      # the one variant with a recipe of its own
    assert averaged.model == best.model and (averaged.train.weight_ema, averaged.train.average_best_last) == (
        0.999, True) and averaged.train.epochs == profile.train.epochs
    assert profile.train.epochs["crt"] == get_profile("smoke").train.epochs["crt"]                  # untouched
    assert RunSpec("crt", "g", 1, "plan").run_id("default") == "default_crt-plan_g_s1"
    assert RunSpec("crt", "g", 1).run_id("default") == "default_crt_g_s1"
    with pytest.raises(ValueError, match="unknown CRT variant"):
        RunSpec("crt", "g", 0, "bogus")
    with pytest.raises(ValueError, match="CRT variant"):
        RunSpec("aben", "g", 0, "plan")
    assert variant_label("crt-plan") == "CRT + spatial plan" and variant_label("crt") is None
    assert variant_method("crt", "") == "crt"


def test_the_grid_adds_variants_after_the_papers_runs_for_every_seed():
    profile = get_profile("smoke")
    plain = grid(profile)
    with_variants = grid(profile, variants=("plan", "best"))
    assert with_variants[:len(plain)] == plain
    added = with_variants[len(plain):]
    assert [(s.variant, s.seed) for s in added] == [(v, s) for v in ("plan", "best") for s in profile.seeds]
    assert all(s.method == "crt" and s.condition == "g" for s in added)


def _run(root: Path, run_id: str, method: str, variant: str, cider: float) -> None:
    d = root / run_id
    d.mkdir(parents=True)
    run = {"profile": "fake", "method": method, "condition": "g", "seed": 0, "streams": []}
    if variant:
        run["variant"] = variant
    (d / "run.json").write_text(json.dumps(run))
    prof = variant_profile(get_profile("smoke"), variant).to_dict()
    prof["name"] = "fake"
    (d / "config.json").write_text(json.dumps({"method": method, "profile": prof, "schedule": {"name": "constant"},
                                               "data_provenance": {}}))
    (d / "metrics.json").write_text(json.dumps({"BLEU4": 30.0, "ROUGE-L": 50.0, "METEOR": 20.0, "CIDEr-D": cider,
                                                "SPICE": None, "unique_id_share": 40.0 if variant else 4.0}))


def test_variant_runs_load_under_their_own_label_and_get_their_own_table_row(tmp_path):
    root = tmp_path / "runs"
    _run(root, "fake_crt_g_s0", "crt", "", 90.0)
    _run(root, "fake_crt-plan_g_s0", "crt", "plan", 95.0)
    df = load_results(root, "fake")
    assert sorted(df["method"]) == ["crt", "crt-plan"]
    tables = {t.key: t for t in build_tables(root, "fake")}
    rows = {r[0].text: r for r in tables["table2_methods"].rows}
    assert "[ours] CRT + spatial plan" in rows
    crt_ours = next(r for r in tables["table2_methods"].rows if r[0].text == "CRT" and r[1].text == "ours")
    assert crt_ours[3 + 3].text.startswith("90")      # the faithful CRT's own row keeps its own runs
    assert rows["[ours] CRT + spatial plan"][3 + 3].text.startswith("95")
    assert any("named variants" in n for n in tables["table2_methods"].notes)
    dis = [r[0].text for r in tables["table_disambiguation"].rows]
    assert "[ours] CRT + spatial plan" in dis


def test_a_finished_variant_run_is_compared_with_the_variant_profile(tmp_path):
    profile = get_profile("smoke")
    spec = RunSpec("crt", "g", 0, "plan")
    d = tmp_path / spec.run_id(profile.name)
    d.mkdir()
    stored = {"method": "crt", "seed": 0, "streams": list(spec.streams),
              "profile": variant_profile(profile, "plan").to_dict()}
    (d / "config.json").write_text(json.dumps(stored))
    assert finished_config_mismatch(d, variant_profile(profile, "plan"), spec) == []
    diffs = finished_config_mismatch(d, profile, spec)
    assert any("crt.spatial_plan" in x for x in diffs)


def test_every_variant_names_real_model_fields():
    """By their paths under model (``crt.relations``), each one an add-on (the CRT group, or the shared geometry's
    signed variant), never a field the faithful CRT and the baselines share."""
    model = get_profile("smoke").model
    for v in VARIANTS.values():
        for path in v.model_fields:
            model_field(model, path)                                     # a real field (AttributeError if not)
            assert path.startswith("crt.") or path == "displacement_variant", (v.name, path)
    with pytest.raises(ValueError, match="model.crt.nope"):
        with_model_fields(model, {"crt.nope": 1})
    signed = with_model_fields(model, {"crt.relations": "learned", "d_model": 64})
    assert (signed.crt.relations, signed.d_model, model.crt.relations) == ("learned", 64, "none")   # a copy


def _fake_run_one(monkeypatch, summary, diagnostics):
    """grid.run_one with training, evaluation and scoring faked: ``summary`` is what training returns,
    ``diagnostics`` what the model diagnostics return (a callable)."""
    from crt_core.experiments import grid
    monkeypatch.setattr(grid, "train_run", lambda *a, **k: dict(summary))
    monkeypatch.setattr(grid, "evaluate_run", lambda *a, **k: {"predictions": {}, "metrics": {"CIDEr-D": 1.0},
                                                                "samples": 0, "spice_status": "n/a", "decode": {},
                                                                "step": 1})
    monkeypatch.setattr(grid, "write_predictions", lambda *a, **k: None)
    monkeypatch.setattr(grid, "output_scores", lambda *a, **k: {})
    monkeypatch.setattr(grid, "collapse_warning", lambda *a, **k: None)
    monkeypatch.setattr(grid, "load_run_model", lambda *a, **k: (None, None, {}))
    monkeypatch.setattr(grid, "run_diagnostics", diagnostics)
    return grid


def _run_faked(grid, spec, tmp_path):
    from types import SimpleNamespace
    grid.run_one(get_profile("smoke"), spec, tmp_path, SimpleNamespace(test=[]), SimpleNamespace(score=None),
                 progress=False)
    return json.loads((tmp_path / spec.run_id("smoke") / "metrics.json").read_text())


def test_a_variant_runs_metrics_carry_its_held_out_checks(tmp_path, monkeypatch):
    held_out = {"same_kind_auc_valid": {"auc": 0.9, "pairs": 10, "positives": 2},
                "plan_threshold_valid": {"threshold": 0.6, "rule": "rate"}}
    grid = _fake_run_one(monkeypatch, {"best_epoch": 1.0, **held_out}, lambda *a, **k: {"probe_lookalike": 61.0})
    metrics = _run_faked(grid, grid.RunSpec("crt", "g", 0, "best"), tmp_path)
    assert {k: metrics[k] for k in held_out} == held_out
    assert metrics["probe_lookalike"] == 61.0                     # and the diagnostics that need the model


def test_the_main_job_trains_the_study_rows_and_smoke_only_the_combination():
    from crt_core.experiments.variants import default_variants
    assert default_variants("smoke") == ("best",)
    assert default_variants("default") == ("signed", "position", "relations", "best")
    assert set(default_variants("paper")) <= set(VARIANTS)


def test_the_model_diagnostics_run_for_crt_g_and_its_variants_only(tmp_path, monkeypatch):
    calls = []
    grid = _fake_run_one(monkeypatch, {"best_epoch": 1.0},
                         lambda *a, **k: calls.append(1) or {"run_diagnostics_status": "ok"})
    specs = (grid.RunSpec("crt", "g", 0), grid.RunSpec("crt", "g", 0, "signed"), grid.RunSpec("crt", "f", 0),
             grid.RunSpec("aben", "g", 0))
    status = {s.run_id("smoke"): _run_faked(grid, s, tmp_path)["run_diagnostics_status"] for s in specs}
    assert len(calls) == 2 and status["smoke_crt_g_s0"] == "ok" and status["smoke_crt-signed_g_s0"] == "ok"
    assert status["smoke_crt_f_s0"].startswith("n/a") and status["smoke_aben_g_s0"].startswith("n/a")


def test_a_checkpoint_without_a_run_record_names_its_variant():
    from crt_core.experiments.variants import variant_of

    profile = get_profile("default")
    assert variant_of(profile) == ""
    assert {name: variant_of(variant_profile(profile, name)) for name in VARIANTS} == {n: n for n in VARIANTS}


def test_the_main_job_trains_the_diagnostic_variants_on_one_seed_and_the_readme_says_so():
    from pathlib import Path

    from crt_core.experiments.variants import DIAGNOSTIC_VARIANTS, main_job_seeds

    assert main_job_seeds("default", "signed", (0, 1, 2)) == (0,)
    assert main_job_seeds("default", "best", (0, 1, 2)) == (0, 1, 2)       # a row the claims test: every seed
    assert main_job_seeds("paper", "signed", (0, 1, 2, 3, 4)) == (0, 1, 2, 3, 4)
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "DIAGNOSTIC_VARIANTS" in readme and all(VARIANTS[v].description in readme for v in DIAGNOSTIC_VARIANTS)


def test_the_main_job_trains_variant_best_under_f_on_every_seed_and_smoke_under_g_only(monkeypatch):
    """The thesis tested on the variant (the claims row "[ours] CRT + all the variants (g) above (f)") needs best's
    (f) runs on every seed of the profile: the runs that notebook 04's variant cell asks ensure_runs for include
    them, beside best (g) on the same seeds; under smoke best trains under (g) alone."""
    import pandas as pd

    from crt_core.experiments import grid as grid_module
    from crt_core.experiments.variants import default_variants, main_job_conditions

    asked = []
    monkeypatch.setattr(grid_module, "run_grid", lambda profile, specs, **k: asked.append(list(specs)) or pd.DataFrame())
    seeds = get_profile("default").seeds
    grid_module.ensure_runs("default", methods=("crt",), conditions=("g",), progress=False,
                            variants=default_variants("default"))
    runs = {(s.variant, s.condition, s.seed) for s in asked[-1]}
    assert {("best", "f", s) for s in seeds} | {("best", "g", s) for s in seeds} <= runs
    assert not {(v, c, s) for v, c, s in runs if c == "f" and v != "best"}      # the diagnostics: (g) only
    assert ("", "f", seeds[0]) not in runs                 # conditions=("g",): no faithful (f) run is asked here
    assert main_job_conditions("default", "best") == ("g", "f") == main_job_conditions("paper", "best")
    assert main_job_conditions("smoke", "best") == ("g",) and main_job_conditions("default", "signed") == ("g",)
    grid_module.ensure_runs("smoke", methods=("crt",), conditions=("g",), progress=False,
                            variants=default_variants("smoke"))
    assert {(s.variant, s.condition) for s in asked[-1] if s.variant} == {("best", "g")}
    assert RunSpec("crt", "f", 2, "best").run_id("default") == "default_crt-best_f_s2"

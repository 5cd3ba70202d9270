"""ModelConfig's groups (crt_core/model_config.py): the paper's CRT with every add-on closed by default, a model config
saved flat before the groups read into the nested form (the committed models/default and results/runs files), run
fingerprints that do not tell the two forms apart, and ``--set`` on the group paths with the old flat names refused
by name."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from crt_core.config import (ABENConfig, CRTAddOns, LSTMDecoderConfig, ModelConfig, SATConfig, apply_overrides,
                             get_profile)
from crt_core.errors import UserError
from crt_core.experiments.grid import RunSpec, finished_config_mismatch
from crt_core.experiments.variants import variant_profile
from crt_core.model_config import MOVED_FIELDS, model_field, moved_field_message, nested_model_dict
from crt_core.report.figures.viz import run_aux_loss
from crt_core.training.checkpoint import CheckpointError
from crt_core.training.run_config import (check_same_run, differing_fields, model_config_from_dict,
                                          profile_from_dict, run_fingerprint)

REPO = Path(__file__).resolve().parents[1]
SHIPPED_CONFIG = REPO / "models" / "default" / "config.json"
FLAT = {"method": "aben", "d_model": 64, "streams": ["target"], "displacement_variant": "signed",
        "position_in_crb": True, "relations": "learned", "relation_dim": 8, "same_kind_weight": 2.0,
        "spatial_plan": True, "plan_weight": 0.5, "plan_threshold": 0.4, "plan_inputs": "score", "source_bin": True,
        "lstm_hidden": 32, "att_dim": 16, "embed_dim": 8, "doubly_stochastic": 0.3, "aben_att_loss": 0.7,
        "aben_box_inputs": True}


def test_the_default_model_config_is_the_papers_crt_with_every_add_on_closed():
    model = ModelConfig()
    assert (model.method, model.displacement_variant, model.crt) == ("crt", "paper", CRTAddOns())
    assert (model.crt.position_in_crb, model.crt.relations, model.crt.spatial_plan, model.crt.source_bin) == \
        (False, "none", False, False)
    assert get_profile("default").model.crt == CRTAddOns() and get_profile("paper").model.crt == CRTAddOns()
    assert get_profile("smoke").model.lstm == LSTMDecoderConfig(hidden_dim=48, att_dim=32, embed_dim=32)
    assert ModelConfig().crt is not ModelConfig().crt                     # each config its own group


def test_every_moved_field_names_a_real_field_and_every_old_field_moved():
    model = ModelConfig()
    for old, new in MOVED_FIELDS.items():
        model_field(model, new)                                           # AttributeError if not a field
        assert not hasattr(model, old)
    grouped = {f"{g}.{f.name}" for g in ("crt", "lstm", "sat", "aben")
               for f in dataclasses.fields(getattr(model, g))}
    assert grouped == set(MOVED_FIELDS.values())                          # no group field without its old name


def test_a_flat_model_config_reads_into_the_nested_form():
    nested = nested_model_dict(FLAT)
    assert nested["crt"] == {"position_in_crb": True, "relations": "learned", "relation_dim": 8,
                             "same_kind_weight": 2.0, "spatial_plan": True, "plan_weight": 0.5,
                             "plan_threshold": 0.4, "plan_inputs": "score", "source_bin": True}
    assert (nested["lstm"], nested["sat"], nested["aben"]) == (
        {"hidden_dim": 32, "att_dim": 16, "embed_dim": 8}, {"doubly_stochastic": 0.3},
        {"att_loss": 0.7, "box_inputs": True})
    assert not set(MOVED_FIELDS) & set(nested)
    assert nested["displacement_variant"] == "signed" and nested["d_model"] == 64      # the shared ones stay
    cfg = model_config_from_dict(FLAT)
    assert cfg == ModelConfig(method="aben", d_model=64, streams=("target",), displacement_variant="signed",
                              crt=CRTAddOns(True, "learned", 8, 2.0, True, 0.5, 0.4, "score", True),
                              lstm=LSTMDecoderConfig(32, 16, 8), sat=SATConfig(0.3), aben=ABENConfig(0.7, True))
    assert nested_model_dict(dataclasses.asdict(cfg)) == dataclasses.asdict(cfg)       # nested: as it is
    assert model_config_from_dict(dataclasses.asdict(cfg)) == cfg
    assert nested_model_dict({"d_model": 16}) == {"d_model": 16}          # fields it predates stay absent ...
    assert model_config_from_dict({"d_model": 16}) == ModelConfig(d_model=16)   # ... and read as the defaults


def test_a_flat_key_beside_its_nested_place_must_agree():
    """A script that set one flat key into a nested config (``ckpt["config"]["model"]["plan_threshold"] = τ``)."""
    mixed = {"crt": {"spatial_plan": True, "plan_threshold": 0.5}, "plan_threshold": 0.5}
    assert nested_model_dict(mixed) == {"crt": {"spatial_plan": True, "plan_threshold": 0.5}}
    assert nested_model_dict({"crt": {"spatial_plan": True}, "plan_threshold": 0.3})["crt"]["plan_threshold"] == 0.3
    with pytest.raises(ValueError, match="model.plan_threshold=0.3 .*disagrees with model.crt.plan_threshold=0.5"):
        nested_model_dict({"crt": {"plan_threshold": 0.5}, "plan_threshold": 0.3})
    with pytest.raises(ValueError, match="unknown field"):
        model_config_from_dict({"crt": {"nope": 1}})
    with pytest.raises(ValueError, match="model.crt: expected an object"):
        model_config_from_dict({"crt": "learned"})


def test_the_shipped_model_folders_flat_config_reads_as_its_variant():
    saved = json.loads(SHIPPED_CONFIG.read_text(encoding="utf-8"))
    assert "relations" in saved["profile"]["model"] and "crt" not in saved["profile"]["model"]   # written flat
    profile = profile_from_dict(saved["profile"])
    model = profile.model
    assert (model.displacement_variant, model.crt.position_in_crb, model.crt.relations, model.crt.spatial_plan,
            model.crt.plan_inputs, model.crt.source_bin) == ("signed", True, "learned", True, "score", True)
    assert model.crt.plan_threshold == saved["profile"]["model"]["plan_threshold"]
    assert model.lstm == LSTMDecoderConfig(saved["profile"]["model"]["lstm_hidden"],
                                           saved["profile"]["model"]["att_dim"], saved["profile"]["model"]["embed_dim"])
    assert profile_from_dict(profile.to_dict()) == profile                 # the nested form round-trips
    assert profile_from_dict(saved["run_config"]["profile"]).model == dataclasses.replace(
        model, crt=dataclasses.replace(model.crt, plan_threshold=0.5))     # the run's own, before calibration


def _committed_run_configs() -> list[Path]:
    return sorted((REPO / "results" / "runs").glob("*/config.json"))


def test_every_committed_run_config_has_the_fingerprint_of_its_nested_form():
    """The committed runs, all saved flat, are not stale only because the model config is now nested."""
    files = _committed_run_configs()
    assert files
    for path in files:
        stored = json.loads(path.read_text(encoding="utf-8"))
        nested = {**stored, "profile": profile_from_dict(stored["profile"]).to_dict()}
        assert "crt" in nested["profile"]["model"] and "relations" in stored["profile"]["model"]
        assert run_fingerprint(stored) == run_fingerprint(nested), path.parent.name
    fp = run_fingerprint(json.loads(files[0].read_text(encoding="utf-8")))
    assert run_fingerprint(fp) == fp                                        # a fingerprint is its own fingerprint


def _flat(profile_dict: dict) -> dict:
    """``profile_dict`` with its model config written as before the groups."""
    model = dict(profile_dict["model"])
    for old, new in MOVED_FIELDS.items():
        group, name = new.split(".")
        model[old] = model[group][name]
    for group in ("crt", "lstm", "sat", "aben"):
        model.pop(group)
    return {**profile_dict, "model": model}


def test_resuming_from_a_checkpoint_saved_flat_is_the_same_run(tmp_path):
    profile = get_profile("smoke")
    now = run_fingerprint({"profile": profile.to_dict(), "method": "crt", "seed": 0})
    saved = {"profile": _flat(profile.to_dict()), "method": "crt", "seed": 0}
    assert saved != now
    check_same_run(tmp_path / "last.pt", {"run_config": saved}, now)        # no error: the same run
    changed = dict(saved, profile={**saved["profile"], "model": {**saved["profile"]["model"], "relations": "cosine"}})
    with pytest.raises(CheckpointError, match=r"profile.model.crt.relations: checkpoint has 'cosine', this run has "
                                              r"'none'"):
        check_same_run(tmp_path / "last.pt", {"run_config": changed}, now)
    assert differing_fields(run_fingerprint(changed), now) == [("profile.model.crt.relations", "cosine", "none")]


def test_a_finished_run_saved_flat_is_reused_and_its_differences_named(tmp_path):
    profile = get_profile("smoke")
    spec = RunSpec("crt", "g", 0, "plan")
    run_dir = tmp_path / spec.run_id(profile.name)
    run_dir.mkdir()
    stored = {"method": "crt", "seed": 0, "streams": list(spec.streams),
              "profile": _flat(variant_profile(profile, "plan").to_dict())}
    (run_dir / "config.json").write_text(json.dumps(stored))
    assert finished_config_mismatch(run_dir, variant_profile(profile, "plan"), spec) == []
    assert finished_config_mismatch(run_dir, profile, spec) == [
        "model.crt.spatial_plan: run has True, profile 'smoke' has False"]
    del stored["profile"]["model"]["source_bin"]                            # a field the run predates: skipped
    (run_dir / "config.json").write_text(json.dumps(stored))
    assert finished_config_mismatch(run_dir, variant_profile(profile, "plan"), spec) == []


def test_overrides_take_the_group_paths_and_refuse_the_flat_names_by_name():
    profile = apply_overrides(get_profile("smoke"), ["model.crt.relations=cosine", "model.lstm.hidden_dim=16",
                                                    "model.aben.box_inputs=true", "model.sat.doubly_stochastic=0"])
    assert (profile.model.crt.relations, profile.model.lstm.hidden_dim, profile.model.aben.box_inputs,
            profile.model.sat.doubly_stochastic) == ("cosine", 16, True, 0.0)
    assert get_profile("smoke").model.crt.relations == "none"              # a fresh profile is untouched
    for old, new in MOVED_FIELDS.items():
        with pytest.raises(UserError, match=rf"model\.{old} is now model\.{new.replace('.', '[.]')}"):
            apply_overrides(get_profile("smoke"), [f"model.{old}=1"])
    with pytest.raises(UserError, match="model.crt is a group of fields; set one of them"):
        apply_overrides(get_profile("smoke"), ['model.crt={"relations": "cosine"}'])
    with pytest.raises(UserError, match="unknown field 'model.crt.nope'"):
        apply_overrides(get_profile("smoke"), ["model.crt.nope=1"])
    with pytest.raises(UserError, match="model.crt.relations='foo': must be one of"):
        apply_overrides(get_profile("smoke"), ["model.crt.relations=foo"])
    assert moved_field_message("d_model") is None


def test_the_training_curves_read_the_auxiliary_weight_from_either_form(tmp_path):
    for name, model in (("flat", {"doubly_stochastic": 0.5}), ("nested", {"sat": {"doubly_stochastic": 0.5}})):
        run = tmp_path / name
        (run / "curves").mkdir(parents=True)
        (run / "curves" / "loss.jsonl").write_text(json.dumps({"samples": 1, "aux_loss": 2.0}))
        (run / "config.json").write_text(json.dumps({"method": "sat", "profile": {"model": model}}))
        assert run_aux_loss(run) == (
            "sat", "doubly stochastic attention penalty (model.sat.doubly_stochastic = 0.5)", 0.5)

"""Training to the plateau (patience, epoch cap, eval frequency), the per-method recipe, ORT ≠ ablation (a),
and the output diagnostics."""
from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from crt_core.config import ABENConfig, ModelConfig, TrainConfig, get_profile
from crt_core.evaluation.diagnostics import (collapse_warning, has_spatial_expression, object_phrase,
                                             output_diagnostics)
from crt_core.data.splits import samples_of
from crt_core.models import build_model
from crt_core.training import TrainOptions, train_run
from crt_core.training.plateau import eval_interval, patience_exhausted, run_train_config
from crt_core.training.precision import resolve_bf16
from crt_core.training.tiny import crash_then_resume, tiny_job, tiny_score


def constant_score(candidates, references):
    return {"CIDEr-D": 1.0}


def _plateau_profile(patience=2, min_evals=3, cap=6):
    profile, data = tiny_job(seed=0)
    profile.train = dataclasses.replace(profile.train, evals_per_epoch=2.0, patience=patience, min_evals=min_evals,
                                        epochs={m: cap for m in profile.train.epochs})
    return profile, data


def test_eval_interval_and_patience_rule():
    assert eval_interval(TrainConfig(evals_per_epoch=4.0), 100) == 25
    assert eval_interval(TrainConfig(evals_per_epoch=3.0), 100) == 34
    assert eval_interval(TrainConfig(eval_every_samples=500), 100) == 500
    cfg = TrainConfig(patience=3, min_evals=8)
    assert not patience_exhausted(cfg, 7, 5)            # too few points yet
    assert patience_exhausted(cfg, 8, 3) and not patience_exhausted(cfg, 9, 2)
    assert not patience_exhausted(TrainConfig(patience=None), 100, 100)


def test_run_train_config_scales_noam_warmup_to_the_cap():
    cfg = TrainConfig(warmup_fraction=0.1)
    assert run_train_config(cfg, "ort", 500).schedule == "noam"
    assert run_train_config(cfg, "ort", 500).warmup == 50
    assert run_train_config(cfg, "crt", 500).schedule == "constant"
    assert run_train_config(dataclasses.replace(cfg, warmup_fraction=None, warmup=7), "ort", 500).warmup == 7


def test_profiles_state_caps_patience_and_eval_frequency():
    paper = get_profile("paper").train
    assert paper.epochs == {"crt": 10, "ort": 20, "sat": 20, "aben": 30} and paper.aben_max_samples == 4000
    for name in ("default", "paper"):
        t = get_profile(name).train
        assert t.patience is not None and t.min_evals >= 8 and t.evals_per_epoch > 0


def test_run_stops_on_patience_and_records_why(tmp_path):
    profile, data = _plateau_profile()
    summary = train_run(profile, "crt", None, 0, tmp_path / "run", data,
                        options=TrainOptions(checkpoint_every=5, log_every=3, score_fn=constant_score, progress=False))
    curve = [json.loads(x) for x in (tmp_path / "run" / "curves" / "valid.jsonl").read_text().splitlines()]
    assert summary["stop_reason"] == "patience"
    assert summary["validations"] == len(curve) == 3           # first is best; 2 more without improvement
    assert summary["best_step"] == curve[0]["step"] and summary["best_epoch"] == curve[0]["epoch"]
    assert summary["steps"] < 6 * 12 and summary["eval_every_samples"] == 24


def test_run_without_patience_stops_at_the_cap(tmp_path):
    profile, data = _plateau_profile(patience=None, cap=2)
    summary = train_run(profile, "crt", None, 0, tmp_path / "run", data,
                        options=TrainOptions(log_every=3, score_fn=tiny_score, progress=False))
    assert summary["stop_reason"] == "epoch_cap" and summary["steps"] == 2 * 12
    assert summary["validations"] >= 4 and summary["inputs"] == ["target region", "destination region",
                                                                 "context region"]


def test_resume_after_crash_stops_at_the_same_step(tmp_path):
    profile, data = _plateau_profile(patience=2, min_evals=4, cap=4)
    opts = TrainOptions(checkpoint_every=4, log_every=3, score_fn=constant_score, progress=False)
    ref = train_run(profile, "crt", None, 0, tmp_path / "ref", data, options=opts)

    got = crash_then_resume(profile, data, tmp_path / "run", opts, crash_step=10)
    assert got["resumed_from_step"] == 8
    for key in ("steps", "stop_reason", "best_step", "best_epoch", "validations", "final_valid"):
        assert got[key] == ref[key], key
    a = torch.load(tmp_path / "ref" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "run" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def _tiny_model_config(method, streams):
    return ModelConfig(method=method, streams=streams, feat_dim=16, d_model=16, n_heads=2, n_enc_layers=1,
                       n_dec_layers=1, d_ff=32, dropout=0.0, vocab_size=20, max_regions=8,
                       displacement_variant="ort" if method == "ort" else "paper")


def test_ort_is_not_ablation_a():
    torch.manual_seed(0)
    ort = build_model(_tiny_model_config("ort", ("context",))).eval()
    torch.manual_seed(0)
    crt_a = build_model(_tiny_model_config("crt", ("context",))).eval()
    assert "crb.role_embedding.weight" in crt_a.state_dict() and not any("role" in k for k in ort.state_dict())
    assert ort.num_parameters() != crt_a.num_parameters()
    profile, data = tiny_job(seed=0)
    feats = data.store.batch(samples_of(data.valid)[:3])
    tokens = torch.tensor([[1, 5, 6, 7]] * 3)
    a, b = ort(feats, tokens).logits, crt_a(feats, tokens).logits
    assert a.shape == b.shape and not torch.allclose(a, b)


def test_baseline_runs_record_their_real_inputs(tmp_path):
    from crt_core.training.run_config import model_inputs, run_model_config

    profile, data = tiny_job(seed=0)
    ort = run_model_config(profile, "ort", None, data)
    assert ort.streams == ("context",) and ort.displacement_variant == "ort"
    assert run_model_config(profile, "sat", None, data).streams == ()
    aben = run_model_config(profile, "aben", None, data)
    assert aben.streams == ("target",) and model_inputs(aben) == ("target crop", "whole-image grid")
    assert "target box coordinates" in model_inputs(dataclasses.replace(aben, aben=ABENConfig(box_inputs=True)))


def test_output_diagnostics_and_spatial_rule():
    assert object_phrase("pick up the can next to the cup and put it in the top left box") == \
        "pick up the can next to the cup".split()
    assert has_spatial_expression("pick up the can next to the cup and put it in the top left box")
    assert not has_spatial_expression("pick up the blue can and put it in the upper right box")
    assert has_spatial_expression("move the leftmost bottle to the bottom right box")
    assert not has_spatial_expression("move the red bottle to the bottom right box")
    preds = {f"{i}.png#{j}": "move the can to the top left box" for i in range(8) for j in range(3)}
    diag = output_diagnostics(preds)
    assert diag["distinct_sentences"] == 1 and diag["input_independent"]
    assert diag["distinct_per_object"] == pytest.approx(100 / 24) and diag["mean_length"] == 8
    assert "do not depend on its input" in collapse_warning("r", diag)
    preds["0.png#0"], preds["1.png#0"] = "take the cup beside the pen to the top right box", "x y"
    diag = output_diagnostics(preds)
    assert diag["distinct_sentences"] == 3 and not diag["input_independent"]   # 3 >= 25% of 8 images
    assert diag["spatial_share"] == pytest.approx(100 / 24) and collapse_warning("r", diag) is None


def test_bf16_setting_resolves_and_records():
    assert resolve_bf16(False, torch.device("cpu")) == (False, "fp32 (train.bf16=false)")
    used, note = resolve_bf16("auto", torch.device("cpu"))
    assert isinstance(used, bool) and note
    assert resolve_bf16(True, torch.device("cpu"))[0] is True
    with pytest.raises(ValueError, match="train.bf16"):
        resolve_bf16("sometimes", torch.device("cpu"))


def test_diagnostics_table_warns_on_collapsed_runs(capsys):
    import pandas as pd

    from crt_core.evaluation.diagnostics import diagnostics_table

    df = pd.DataFrame([{"run_id": "a", "distinct_sentences": 1, "test_images": 20, "test_objects": 100,
                        "input_independent": True, "stop_reason": "patience"},
                       {"run_id": "b", "distinct_sentences": 50, "test_images": 20, "test_objects": 100,
                        "input_independent": False, "stop_reason": "epoch_cap"}])
    table = diagnostics_table(df)
    assert list(table.index) == ["a", "b"] and "stop_reason" in table.columns
    out = capsys.readouterr().out
    assert "WARNING a" in out and "WARNING b" not in out
    assert len(diagnostics_table(pd.DataFrame([{"run_id": "old", "BLEU4": 1.0}]))) == 1   # runs before issue 10


def test_collapse_of_a_run_without_target_is_a_note_printed_once_and_rounded(capsys):
    """SAT, ORT and CRT (a), (b), (d) see no target: their collapse is by design (a NOTE naming why), any other
    collapse a WARNING. The table prints each once and shows rounded numbers (distinct per image as sentences)."""
    import pandas as pd

    from crt_core.evaluation.diagnostics import diagnostics_table, target_blind

    assert [target_blind(m, c) for m, c in (("sat", "g"), ("ort", "g"), ("aben", "g"), ("crt", "g"), ("crt", "a"),
                                            ("crt", "b"), ("crt", "c"), ("crt", "d"), ("crt-best", "g"))] == \
        [True, True, False, False, True, True, False, True, False]
    row = {"distinct_sentences": 1, "test_images": 20, "test_objects": 481, "input_independent": True,
           "distinct_per_object": 100 / 481, "distinct_per_image": 1550.0, "best_epoch": 0.375564}
    df = pd.DataFrame([{"run_id": "t_sat_g_s0", "method": "sat", "condition": "g", **row},
                       {"run_id": "t_crt_g_s0", "method": "crt", "condition": "g", **row}])
    table = diagnostics_table(df)
    out = capsys.readouterr().out.splitlines()
    assert out == [line for line in out if line.startswith(("NOTE t_sat_g_s0", "WARNING t_crt_g_s0"))] and len(out) == 2
    assert "SAT sees the whole image only, no target" in out[0] and "1 distinct sentence for" in out[0]
    assert table.loc["t_sat_g_s0", "distinct_per_object"] == 0.2 and table.loc["t_sat_g_s0", "best_epoch"] == 0.38
    assert table.loc["t_sat_g_s0", "distinct_per_image"] == 15.5   # 1550 (×100 in metrics.json)


def test_the_best_final_weight_average_becomes_best_pt_only_when_validation_scores_it_higher(tmp_path):
    """train.average_best_last: one run without it gives best.pt (the first validation, the scores falling after)
    and last.pt; the same run with it scores one more validation, of the average. Scored above the best point it
    becomes best.pt, exactly the average of the first run's best.pt and last.pt; scored below, best.pt stays."""
    from crt_core.training.checkpoint import load_checkpoint
    from crt_core.training.weight_average import average_states

    profile, data = _plateau_profile(patience=None, cap=2)

    def falling(then):
        calls = []

        def score(candidates, references):
            calls.append(1)
            return {"CIDEr-D": then if len(calls) > n_plain else 10.0 - len(calls)}
        return score

    n_plain = 10 ** 6
    plain = train_run(profile, "crt", None, 0, tmp_path / "plain", data,
                      options=TrainOptions(log_every=3, score_fn=falling(0.0), progress=False))
    n_plain = plain["validations"]
    assert "best_last_average" not in plain and plain["best_step"] < plain["steps"]
    averaged = dataclasses.replace(profile, train=dataclasses.replace(profile.train, average_best_last=True))
    runs = {}
    for name, then in (("kept", 100.0), ("dropped", -100.0)):
        runs[name] = train_run(averaged, "crt", None, 0, tmp_path / name, data,
                               options=TrainOptions(log_every=3, score_fn=falling(then), progress=False))
    assert runs["kept"]["best_last_average"] == {"value": 100.0, "best_value": 9.0, "kept": True}
    assert runs["dropped"]["best_last_average"]["kept"] is False

    def weights(name, file):
        return load_checkpoint(tmp_path / name / file)["model"]

    want = average_states(weights("plain", "best.pt"), weights("plain", "last.pt"))
    got = weights("kept", "best.pt")
    assert all(torch.equal(got[k], want[k]) for k in want)
    assert load_checkpoint(tmp_path / "kept" / "best.pt")["averaged_with_final"] is True
    assert all(torch.equal(weights("dropped", "best.pt")[k], v) for k, v in weights("plain", "best.pt").items())
    assert all(torch.equal(weights("kept", "last.pt")[k], v) for k, v in weights("plain", "last.pt").items())


def test_average_states_averages_floats_and_names_a_mismatch():
    from crt_core.training.weight_average import average_states

    a = {"w": torch.tensor([1.0, 3.0]), "n": torch.tensor([7])}
    b = {"w": torch.tensor([3.0, 5.0]), "n": torch.tensor([9])}
    out = average_states(a, b)
    assert out["w"].tolist() == [2.0, 4.0] and out["n"].tolist() == [9]
    with pytest.raises(ValueError, match="names"):
        average_states(a, {"w": b["w"]})
    with pytest.raises(ValueError, match="shape"):
        average_states(a, {"w": torch.zeros(3), "n": b["n"]})


def test_a_method_of_its_own_patience_takes_it_and_the_others_keep_the_profiles():
    from crt_core.config import TrainConfig
    from crt_core.training.plateau import run_train_config, stopping_rule

    cfg = TrainConfig(patience=12, min_evals=8, blind_patience=4, blind_min_evals=4,
                      method_patience={"aben": 24}, method_min_evals={"aben": 48})
    assert (stopping_rule(cfg, True, "aben").patience, stopping_rule(cfg, True, "aben").min_evals) == (24, 48)
    assert (stopping_rule(cfg, True, "crt").patience, stopping_rule(cfg, True, "crt").min_evals) == (12, 8)
    assert (stopping_rule(cfg, False, "sat").patience, stopping_rule(cfg, False, "sat").min_evals) == (4, 4)
    assert run_train_config(cfg, "aben", cap_steps=100).patience == 24

"""Scoring units: object (one sentence against all its instructions) vs instruction (against each one alone)."""
import json

import pytest

from crt_core.cli import main
from crt_core.evaluation.metrics import MetricsInputError, cider_d
from crt_core.evaluation.units import UNITS, score_in_unit, unit_samples
from crt_core.experiments.results import load_results
from crt_core.training.tiny import tiny_score

REFS = {
    "1.png#0": ["put the red can in the top left box", "move the crimson soda to the upper left bin",
                "the red can goes to the top left"],
    "1.png#1": ["move the blue cup to the lower right box", "put the blue mug in the bottom right bin"],
    "2.png#0": ["take the green bottle to the upper right box"],
}
PREDS = {"1.png#0": "put the red can in the top left box",           # equal to the object's first instruction
         "1.png#1": "move the blue cup to the right box",
         "2.png#0": "take the green bottle to the top right box"}


def test_instruction_unit_has_one_sample_per_instruction_with_its_own_reference():
    cands, refs = unit_samples(PREDS, REFS, "object")
    assert cands == PREDS and refs == REFS
    cands, refs = unit_samples(PREDS, REFS, "instruction")
    assert len(cands) == len(refs) == sum(len(r) for r in REFS.values()) == 6
    assert refs["1.png#0@1"] == ["move the crimson soda to the upper left bin"]
    assert cands["1.png#0@0"] == cands["1.png#0@2"] == PREDS["1.png#0"]    # the object's sentence, repeated
    assert all(len(r) == 1 for r in refs.values())


def test_a_sentence_equal_to_one_instruction_scores_higher_on_it_alone():
    obj_c, obj_r = unit_samples(PREDS, REFS, "object")
    ins_c, ins_r = unit_samples(PREDS, REFS, "instruction")
    obj = dict(zip(obj_c, cider_d(obj_c, obj_r)[1]))
    ins = dict(zip(ins_c, cider_d(ins_c, ins_r)[1]))
    assert ins["1.png#0@0"] > obj["1.png#0"] > 0
    assert ins["1.png#0@1"] < ins["1.png#0@0"]          # the same sentence against another instruction
    a = score_in_unit(PREDS, REFS, "object", tiny_score)
    b = score_in_unit(PREDS, REFS, "instruction", tiny_score)
    assert a["samples"] == 3 and b["samples"] == 6
    assert a["CIDEr-D"] != b["CIDEr-D"] and a["BLEU4"] is None and a["SPICE"] is None   # not computed: None


def test_bad_unit_and_mismatched_keys_are_clear_errors():
    assert UNITS == ("object", "instruction")
    with pytest.raises(ValueError, match="scoring unit"):
        unit_samples(PREDS, REFS, "sentence")
    with pytest.raises(MetricsInputError, match="2.png#0"):
        unit_samples(PREDS, {k: v for k, v in REFS.items() if k != "2.png#0"}, "instruction")
    with pytest.raises(MetricsInputError, match="1.png#1"):
        unit_samples(PREDS, {**REFS, "1.png#1": []}, "instruction")


def test_cli_unit_flag_reaches_evaluate_and_rejects_bad_values(tmp_path, capsys, monkeypatch):
    import crt_core.cli.runs as cli_runs      # the evaluate command's own binding of evaluate_run

    run = tmp_path / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(b"x")
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(run), "--unit", "sentence"])
    assert exc.value.code == 2 and "--unit" in capsys.readouterr().err
    seen = {}

    def fake_evaluate(run_dir, split, checkpoint, device, out_dir, unit):
        seen["unit"] = unit
        return {"split": split, "unit": unit, "samples": 6, "checkpoint": checkpoint, "step": 1,
                "metrics": {"CIDEr-D": 1.0}, "spice_status": "n/a"}

    monkeypatch.setattr(cli_runs, "evaluate_run", fake_evaluate)
    assert main(["evaluate", str(run), "--unit", "instruction"]) == 0
    out = capsys.readouterr().out
    assert seen["unit"] == "instruction" and "instruction unit (6 samples)" in out
    assert "metrics_test_instruction.json" in out and json.loads(out.split("\n", 1)[1])["unit"] == "instruction"
    assert main(["evaluate", str(run)]) == 0 and seen["unit"] == "object"
    assert "object unit" in capsys.readouterr().out


def test_load_results_flattens_the_instruction_unit(tmp_path):
    d = tmp_path / "t_crt_g_s0"
    d.mkdir()
    (d / "run.json").write_text(json.dumps({"profile": "t", "method": "crt", "condition": "g", "seed": 0}))
    (d / "metrics.json").write_text(json.dumps({
        "BLEU4": 10.0, "CIDEr-D": 50.0, "SPICE": None, "unit": "object", "samples": 3,
        "instruction_unit": {"BLEU4": 8.0, "ROUGE-L": 30.0, "METEOR": 20.0, "CIDEr-D": 70.0, "SPICE": None,
                             "samples": 6, "spice_status": "jars missing"}}))
    old = tmp_path / "t_crt_g_s1"             # a run made before the instruction unit: no such columns for it
    old.mkdir()
    (old / "run.json").write_text(json.dumps({"profile": "t", "method": "crt", "condition": "g", "seed": 1}))
    (old / "metrics.json").write_text(json.dumps({"CIDEr-D": 40.0}))
    df = load_results(tmp_path, "t").set_index("seed")
    assert df.loc[0, "CIDEr-D@instruction"] == 70.0 and df.loc[0, "BLEU4@instruction"] == 8.0
    assert df.loc[0, "samples@instruction"] == 6 and df.loc[0, "unit"] == "object"
    assert {"ROUGE-L@instruction", "METEOR@instruction", "SPICE@instruction"} <= set(df.columns)
    assert "instruction_unit" not in df.columns and "spice_status@instruction" not in df.columns
    assert df.loc[0, "CIDEr-D"] == 50.0 and df.loc[1, "CIDEr-D"] == 40.0

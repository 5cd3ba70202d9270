"""The diagnostics that need the trained model (crt_core.experiments.run_diagnostics): sampled spatial shares and
whether any draw singles the target out, on hand-made scenes; the n/a paths say why; a tiny trained CRT gets
every key."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.experiments.run_diagnostics import KEYS, SAMPLED_KEYS, run_diagnostics, sampled_disambiguation


def _obj(x: float, y: float, category: str, colours: list[str], ambiguous: bool) -> SceneObject:
    meta = {"category": category, "colours": colours, "bin": "bl", "ambiguous": ambiguous}
    return SceneObject(BBox(x, y, 40, 40), "tr", [f"move the {colours[0]} {category} to the top right box"],
                       extra={"synthetic": meta})


@pytest.fixture()
def scene() -> Scene:
    # 0, 1: two red cans side by side (look-alikes); 2: a green cup
    return Scene("1.png", [_obj(100, 400, "can", ["red"], True), _obj(200, 400, "can", ["red"], True),
                           _obj(100, 100, "cup", ["green"], False)])


def test_sampled_shares_pool_the_draws_and_any_hit_counts_a_target_once(scene):
    plain, left = "move the red can to the top right box", "move the left red can to the top right box"
    cup, cup_left = "move the green cup to the top right box", "move the left green cup to the top right box"
    sets = [{"1.png#0": plain, "1.png#1": plain, "1.png#2": cup},
            {"1.png#0": left, "1.png#1": plain, "1.png#2": cup_left}]
    out = sampled_disambiguation(sets, [scene])
    assert out["sampled_spatial_share_lookalike"] == pytest.approx(25.0)   # 1 of the 4 look-alike draws
    assert out["sampled_spatial_share_other"] == pytest.approx(50.0)       # 1 of the 2 cup draws
    assert out["sampled_unique_id_any"] == pytest.approx(50.0)             # can 0 in draw 2; can 1 never
    sets[1]["1.png#1"] = "move the right red can to the top right box"
    assert sampled_disambiguation(sets, [scene])["sampled_unique_id_any"] == pytest.approx(100.0)


def test_sampled_shares_are_none_without_synthetic_metadata(scene):
    bare = Scene("1.png", [dataclasses.replace(o, extra={}) for o in scene.objects])
    out = sampled_disambiguation([{"1.png#0": "move the red can to the top right box"}], [bare])
    assert out == {k: None for k in SAMPLED_KEYS}
    with pytest.raises(ValueError, match="no prediction sets"):
        sampled_disambiguation([], [scene])


def _with_meta(data):
    """tiny_job's scenes, each object given synthetic metadata from its own instruction (colour, thing)."""
    def meta(obj, ambiguous):
        words = obj.instructions[0].split()
        return {"category": words[3], "colours": [words[2]], "bin": "bl", "ambiguous": ambiguous}

    def scenes(split):
        return [dataclasses.replace(s, objects=[dataclasses.replace(o, extra={"synthetic": meta(o, k % 2 == 0)})
                                                for k, o in enumerate(s.objects)]) for s in split]
    return dataclasses.replace(data, train=scenes(data.train), valid=scenes(data.valid), test=scenes(data.test))


def test_a_crt_model_gets_every_key_and_other_cases_say_why():
    from crt_core.models import build_model
    from crt_core.training.tiny import tiny_job

    profile, data = tiny_job(images=8, objects=4)
    torch.manual_seed(0)
    model = build_model(dataclasses.replace(profile.model, vocab_size=len(data.vocab)))
    bare = run_diagnostics(model, data, num=2, max_len=12)
    assert {k: bare[k] for k in KEYS} == {k: None for k in KEYS}
    assert bare["run_diagnostics_status"].startswith("n/a: the scenes carry no synthetic metadata")

    data = _with_meta(data)
    out = run_diagnostics(model, data, num=2, max_len=12)
    assert out["run_diagnostics_status"].startswith("ok: 2 samples per test object, probes")
    for key in ("sampled_spatial_share_lookalike", "sampled_spatial_share_other", "probe_lookalike",
                "probe_category"):
        assert 0.0 <= out[key] <= 100.0, key
    assert out["direction_pairs"] == 0 and out["direction_prefers_true"] is None   # no directed references here
    assert model.training                                                          # left as it was found
    assert run_diagnostics(model, data, num=2, max_len=12)["sampled_spatial_share_other"] == \
        out["sampled_spatial_share_other"]                                          # the same seed, the same draws

    ort = build_model(dataclasses.replace(profile.model, method="ort", streams=("context",),
                                          vocab_size=len(data.vocab)))
    assert run_diagnostics(ort, data, num=2)["run_diagnostics_status"] == \
        "n/a: method 'ort' (the diagnostics run for CRT runs)"
    blind = build_model(dataclasses.replace(profile.model, streams=("context", "destination"),
                                            vocab_size=len(data.vocab)))
    out = run_diagnostics(blind, data, num=2, max_len=12)
    assert out["probe_lookalike"] is None and "probes n/a" in out["run_diagnostics_status"]

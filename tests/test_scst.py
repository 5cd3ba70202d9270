"""Self-critical training: the loss pushes toward samples above the greedy baseline, the teacher-forced
log-probability equals the cached decoder's step by step, and the reward on a hand-made batch."""
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID, Vocabulary, tokenize
from crt_core.decoding.rerank import Query
from crt_core.evaluation.cider_reward import CiderReward
from crt_core.training.scst import (ScstConfig, ScstReward, repeat_rows, scst_loss, scst_step, sequence_logprob)

from test_crt import make_batch, model_for, tiny_config

REFS = {"1.png#0": ["move the red can to the top left box"], "1.png#1": ["move the blue cup to the bottom box"]}


def test_the_loss_raises_samples_above_the_baseline_and_lowers_those_below():
    logprob = torch.zeros(1, 2, requires_grad=True)                     # two samples of one object
    loss = scst_loss(logprob, torch.tensor([[2.0, 0.5]]), torch.tensor([1.0]))
    loss.backward()
    assert logprob.grad[0, 0] < 0 < logprob.grad[0, 1]                  # descent: up for r > b, down for r < b
    assert loss.item() == pytest.approx(0.0)
    same = torch.zeros(1, 2, requires_grad=True)
    scst_loss(same, torch.tensor([[1.0, 1.0]]), torch.tensor([1.0])).backward()
    assert torch.equal(same.grad, torch.zeros(1, 2))                    # no advantage, no gradient


def test_teacher_forced_logprob_equals_the_cached_decoder_step_by_step():
    model = model_for(tiny_config())
    batch = make_batch(b=2)
    tokens = torch.tensor([[5, 6, 7, EOS_ID, PAD_ID], [8, EOS_ID, PAD_ID, PAD_ID, PAD_ID]])
    with torch.no_grad():
        fast = sequence_logprob(model, batch, tokens)
        state, cache = model.encode(batch), None
        prev = torch.full((2,), BOS_ID)
        slow = torch.zeros(2)
        for t in range(tokens.shape[1]):
            logits, cache = model.decode_step(prev, t, state, cache)
            step = torch.log_softmax(logits, -1).gather(1, tokens[:, t:t + 1])[:, 0]
            slow += step * (tokens[:, t] != PAD_ID)
            prev = tokens[:, t]
    assert torch.allclose(fast, slow, atol=1e-5)
    rep = repeat_rows(batch, 3)
    assert rep.batch_size == 6 and torch.equal(rep.region_feats[3], batch.region_feats[1])


class FixedListener(nn.Module):
    """Gives object 0 of every scene the logit 0 and object 1 the logit log 3: p(1) = 0.75."""

    def forward(self, tokens, obj_feats, obj_boxes, obj_mask, bin_feats, bin_boxes):
        b = tokens.shape[0]
        return torch.log(torch.tensor([[1.0, 3.0]])).expand(b, 2), torch.zeros(b, 4)


def _store():
    image = SimpleNamespace(object_feats=torch.zeros(2, 3), object_boxes=torch.zeros(2, 4),
                            bin_feats=torch.zeros(4, 3), bin_boxes=torch.zeros(4, 4))
    return SimpleNamespace(images={"1.png": image})


def test_the_reward_is_cider_d_plus_the_weighted_listener_probability():
    vocab = Vocabulary.build([r for refs in REFS.values() for r in refs])
    cider = CiderReward({k: [tokenize(r) for r in v] for k, v in REFS.items()})
    keys = ["1.png#0", "1.png#1"]
    queries = [Query("1.png", 0, "tl"), Query("1.png", 1, "br")]
    sentences = ["move the red can to the top left box", "move the red can to the top left box"]
    plain = ScstReward(cider, REFS)(keys, queries, sentences)
    expected = [cider.score(tokenize(s), [tokenize(r) for r in REFS[k]]) for k, s in zip(keys, sentences)]
    assert plain.tolist() == pytest.approx(expected) and plain[0] > plain[1]
    with_listener = ScstReward(cider, REFS, FixedListener(), _store(), vocab, weight=2.0)(keys, queries, sentences)
    assert (with_listener - plain).tolist() == pytest.approx([2.0 * 0.25, 2.0 * 0.75])
    with pytest.raises(ValueError, match="listener"):
        ScstReward(cider, REFS, weight=1.0)
    with pytest.raises(ValueError, match="reward listener"):
        ScstConfig(listener_weight=1.0)


def test_one_step_on_a_tiny_model_gives_a_finite_loss_and_a_gradient():
    vocab = Vocabulary.build([r for refs in REFS.values() for r in refs])
    model = model_for(tiny_config(vocab_size=len(vocab)))
    model.train()
    batch = make_batch(b=2)
    cfg = ScstConfig(samples=3, max_len=6)
    reward = ScstReward(CiderReward({k: [tokenize(r) for r in v] for k, v in REFS.items()}), REFS)
    loss, record = scst_step(model, batch, list(REFS), [Query("1.png", 0, "tl"), Query("1.png", 1, "br")], vocab,
                             reward, cfg, torch.Generator().manual_seed(0))
    loss.backward()
    assert torch.isfinite(loss) and set(record) == {"reward_sample", "reward_greedy"}
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())


def test_training_keeps_a_curve_and_resumes_at_the_next_epoch(tmp_path, smoke_dataset):
    """Two SCST epochs on the smoke data with a tiny CRT; stopped after one, resumed, the curve is the same as an
    uninterrupted run's."""
    import dataclasses

    from crt_core.config import get_profile
    from crt_core.data.splits import references_of
    from crt_core.models import build_model
    from crt_core.training import prepare_run_data
    from crt_core.training.run_config import run_model_config
    from crt_core.training.scst import scst_train

    profile = get_profile("smoke")
    full = prepare_run_data(profile, smoke_dataset, progress=False)
    data = dataclasses.replace(full, train=full.train[:2], valid=full.valid[:1])   # a few scenes keep it fast
    config = dataclasses.replace(run_model_config(profile, "crt", None, data), dropout=0.0)
    assert 10 < sum(len(s.objects) for s in data.train) < 100
    train_refs = references_of(data.train)
    reward = ScstReward(CiderReward({k: [tokenize(r) for r in v] for k, v in train_refs.items()}),
                        {**train_refs, **references_of(data.valid)})      # idf from train; valid scored too
    cfg = ScstConfig(epochs=2, samples=2, batch_size=32, max_len=8)

    def fresh():
        torch.manual_seed(0)
        return build_model(config)

    from crt_core.stage_timing import SCST_STEPS, VALIDATION, snapshot, stages_since

    before = snapshot()
    whole = scst_train(fresh(), data, cfg, reward, torch.device("cpu"))
    timed = stages_since(before, 0.0)
    n_batches = -(-sum(len(s.objects) for s in data.train) // cfg.batch_size)
    assert timed["calls"][SCST_STEPS] == cfg.epochs * n_batches       # each step in the job's profile
    assert timed["calls"][VALIDATION] == cfg.epochs + 1                # epoch 0 (the CE model) and each epoch
    last = tmp_path / "last.pt"
    scst_train(fresh(), data, dataclasses.replace(cfg, epochs=1), reward, torch.device("cpu"), last_path=last)
    resumed = scst_train(fresh(), data, cfg, reward, torch.device("cpu"), last_path=last)
    assert [c["epoch"] for c in whole["curve"]] == [0, 1, 2] and resumed["curve"][1] == whole["curve"][1]
    assert resumed["curve"][2]["valid_reward"] == pytest.approx(whole["curve"][2]["valid_reward"])
    assert whole["best_epoch"] == max(whole["curve"], key=lambda c: c["valid_reward"])["epoch"]


def test_crt_scst_fine_tunes_a_run_and_scores_it_like_one(smoke_crt_run, tmp_path):
    """``crt scst`` on the session's trained smoke run (copied): RUN/scst/ holds the checkpoint, the curve and a
    metrics.json with the disambiguation diagnostics; a second call reads it back."""
    import json
    import shutil

    from crt_core.cli import main

    run = tmp_path / "run"
    shutil.copytree(smoke_crt_run, run)
    assert main(["scst", str(run), "--epochs", "1", "--samples", "2", "--quiet"]) == 0
    out = run / "scst"
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"CIDEr-D", "unique_id_share", "spatial_share_lookalike", "disambiguation_status",
            "run_diagnostics_status", "direction_prefers_true"} <= set(metrics)    # the model diagnostics too
    assert json.loads((out / "curve.json").read_text())["curve"][-1]["epoch"] == 1
    assert (out / "best.pt").is_file() and metrics["source_run"].endswith("run")
    stamp = (out / "metrics.json").stat().st_mtime_ns
    assert main(["scst", str(run), "--epochs", "1", "--samples", "2", "--quiet"]) == 0
    assert (out / "metrics.json").stat().st_mtime_ns == stamp                  # finished: read back
    assert main(["scst", str(tmp_path / "nothing")]) == 2


def test_a_reward_listener_must_be_train_only_and_not_the_evaluation_listener(tmp_path):
    from crt_core.experiments.scst_runs import check_reward_listener

    check_reward_listener({"splits_seen": ["train"], "seed": 1}, tmp_path / "r.pt")
    with pytest.raises(ValueError, match=r"r.pt: field 'meta.splits_seen'"):
        check_reward_listener({"splits_seen": ["train", "valid"], "seed": 1}, tmp_path / "r.pt")
    with pytest.raises(ValueError, match=r"field 'meta.seed': 0 is the evaluation listener's seed"):
        check_reward_listener({"splits_seen": ["train"], "seed": 0}, tmp_path / "r.pt")


def test_the_leave_one_out_baseline_gives_zero_mean_advantages_per_object():
    from crt_core.training.scst import leave_one_out_baseline

    reward = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 3.0]])
    base = leave_one_out_baseline(reward)
    assert base.tolist() == [[2.5, 2.0, 1.5], [1.5, 1.5, 0.0]]
    assert torch.allclose((reward - base).sum(dim=1), torch.zeros(2))
    with pytest.raises(ValueError, match="baseline"):
        ScstConfig(baseline="mean", samples=1)


def test_a_fine_tuned_run_is_a_row_of_its_own_with_its_label(tmp_path):
    """RUN/scst/metrics.json loads as method <method>+scst, run id <run>/scst, beside the run itself; the tables
    name it after the run's method."""
    import json

    from crt_core.experiments.results import load_results
    from crt_core.experiments.variants import variant_label
    from crt_core.report.tables.tables_methods import method_name

    for name, variant in (("p_crt_g_s0", ""), ("p_crt-best_g_s1", "best")):
        (tmp_path / name / "scst").mkdir(parents=True)
        (tmp_path / name / "run.json").write_text(json.dumps({"profile": "p", "method": "crt", "condition": "g",
                                                               "seed": int(name[-1]), "variant": variant}))
        (tmp_path / name / "metrics.json").write_text(json.dumps({"CIDEr-D": 90.0}))
        (tmp_path / name / "scst" / "metrics.json").write_text(json.dumps({"CIDEr-D": 99.0}))
    df = load_results(tmp_path, "p").set_index("run_id")
    assert df.loc["p_crt_g_s0", "method"] == "crt" and df.loc["p_crt_g_s0/scst", "method"] == "crt+scst"
    assert df.loc["p_crt-best_g_s1/scst", "method"] == "crt-best+scst" and df.loc["p_crt-best_g_s1/scst", "seed"] == 1
    assert df.loc["p_crt_g_s0/scst", "CIDEr-D"] == 99.0 and len(df) == 4
    assert variant_label("crt+scst") == "CRT + SCST (reward CIDEr-D)"
    assert variant_label("crt-best+scst").startswith("CRT + signed geometry") and method_name("crt+scst").startswith("[ours]")


def test_the_main_jobs_scst_rows_are_the_same_fine_tuned_side_by_side_or_one_by_one(tmp_path, smoke_dataset):
    """ensure_scst_runs trains the missing CRT (g) runs, then fine-tunes each seed; two forked workers give the
    numbers one process gives (each fine-tuning seeds itself and runs with train.threads), and a second call
    reads the finished fine-tunings back."""
    import dataclasses
    import shutil

    from crt_core.config import get_profile
    from crt_core.experiments.scst_runs import MAIN_JOB_SCST, ensure_scst_runs
    from crt_core.training import prepare_run_data

    profile = get_profile("smoke")
    profile.data.data_root = str(smoke_dataset)
    profile.features.cache_dir = str(tmp_path / "features")
    profile.seeds, profile.train.threads = (0, 1), 1
    profile.train.epochs = {**profile.train.epochs, "crt": 1}
    data = prepare_run_data(profile)
    cfg = dataclasses.replace(MAIN_JOB_SCST, epochs=1, samples=2)
    profile.train.parallel_runs = 1
    one = ensure_scst_runs(profile, tmp_path / "one", cfg=cfg, data=data)
    shutil.copytree(tmp_path / "one", tmp_path / "two")
    for seed in (0, 1):
        shutil.rmtree(tmp_path / "two" / f"smoke_crt_g_s{seed}" / "scst")
    profile.train.parallel_runs = 2
    two = ensure_scst_runs(profile, tmp_path / "two", cfg=cfg, data=data)
    assert [m["scst_identity"]["scst"]["seed"] for m in two] == [0, 1]
    for a, b in zip(one, two):
        assert a["CIDEr-D"] == pytest.approx(b["CIDEr-D"]) and a["unique_id_share"] == b["unique_id_share"]
    stamp = (tmp_path / "two" / "smoke_crt_g_s1" / "scst" / "metrics.json").stat().st_mtime_ns
    ensure_scst_runs(profile, tmp_path / "two", cfg=cfg, data=data)
    assert (tmp_path / "two" / "smoke_crt_g_s1" / "scst" / "metrics.json").stat().st_mtime_ns == stamp

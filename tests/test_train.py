"""The training loop's parts: eq. (13), the schedule, the seeded data order, checkpoints, a tiny run and evaluation."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import pytest
import torch

from crt_core.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from crt_core.paths import atomic_write_bytes
from crt_core.config import TrainConfig
from crt_core.data.records import Sample
from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID
from crt_core.training import (TrainingData, TrainOptions, caption_loss, epochs_for, evaluate_run, learning_rate,
                               max_train_samples, noam_factor, profile_from_dict, schedule_record, subset_samples,
                               train_run)
from crt_core.training.distributed import resolve_device
from crt_core.training.tiny import tiny_job, tiny_score


# ---------------------------------------------------------------------------------------------------------------
# eq. (13)


def test_caption_loss_is_token_sum_over_samples_ignoring_pad():
    torch.manual_seed(0)
    logits = torch.randn(3, 5, 7)
    targets = torch.tensor([[4, 5, 6, EOS_ID, PAD_ID], [4, EOS_ID, PAD_ID, PAD_ID, PAD_ID], [5, 5, 5, 5, EOS_ID]])
    logp = torch.log_softmax(logits, dim=-1)
    expected = -sum(float(logp[b, t, targets[b, t]]) for b in range(3) for t in range(5)
                    if targets[b, t] != PAD_ID) / 3
    assert math.isclose(float(caption_loss(logits, targets)), expected, rel_tol=1e-5)
    # what the model says at PAD positions cannot change the loss
    noisy = logits.clone()
    noisy[targets == PAD_ID] = 100.0 * torch.randn_like(noisy[targets == PAD_ID])
    assert torch.allclose(caption_loss(noisy, targets), caption_loss(logits, targets))


def test_caption_loss_label_smoothing_matches_definition():
    torch.manual_seed(1)
    logits, eps = torch.randn(2, 3, 6), 0.1
    targets = torch.tensor([[4, EOS_ID, PAD_ID], [5, 4, EOS_ID]])
    logp = torch.log_softmax(logits, dim=-1)
    total = 0.0
    for b in range(2):
        for t in range(3):
            if targets[b, t] != PAD_ID:
                q = torch.full((6,), eps / 6)
                q[targets[b, t]] += 1 - eps
                total += float(-(q * logp[b, t]).sum())
    assert math.isclose(float(caption_loss(logits, targets, label_smoothing=eps)), total / 2, rel_tol=1e-5)
    assert float(caption_loss(logits, targets, 0.1)) != float(caption_loss(logits, targets, 0.0))


def test_caption_loss_rejects_bad_shapes():
    with pytest.raises(ValueError, match="caption_loss"):
        caption_loss(torch.randn(2, 3, 5), torch.zeros(2, 4, dtype=torch.long))


# ---------------------------------------------------------------------------------------------------------------
# schedule


def test_noam_peaks_at_warmup_and_decays_as_inverse_sqrt():
    w = 100
    assert noam_factor(w, w) == pytest.approx(1.0)
    assert noam_factor(1, w) == pytest.approx(1 / w)
    assert noam_factor(50, w) == pytest.approx(0.5)
    assert noam_factor(400, w) == pytest.approx(0.5)           # sqrt(100 / 400)
    values = [noam_factor(s, w) for s in range(1, 1000)]
    assert max(values) == pytest.approx(1.0) and values.index(max(values)) == w - 1
    cfg = TrainConfig(schedule="noam", lr=5e-4, warmup=w)
    assert learning_rate(cfg, w) == pytest.approx(5e-4)
    assert learning_rate(TrainConfig(), 12345) == 5e-4
    assert schedule_record(cfg)["warmup"] == w and "warmup^0.5" in schedule_record(cfg)["formula"]
    with pytest.raises(ValueError, match="train.schedule"):
        learning_rate(TrainConfig(schedule="cosine"), 1)


# ---------------------------------------------------------------------------------------------------------------
# data order


class _RowStore:
    """Feature row i is the value i, so a batch says which samples it holds."""

    def batch(self, samples):
        from crt_core.models.base import FeatureBatch

        ids = torch.tensor([s.object_index for s in samples], dtype=torch.float32)
        return FeatureBatch(region_feats=ids[:, None, None].expand(-1, 2, 3).clone(),
                            region_boxes=torch.zeros(len(samples), 2, 4),
                            region_roles=torch.ones(len(samples), 2, dtype=torch.long))


def _fake_data(n=11, batch_size=3, seed=0, rank=0, world=1):
    samples = [Sample("1.png", i, 0) for i in range(n)]
    lengths = [2 + (i % 4) for i in range(n)]
    tokens = torch.full((n, 7), PAD_ID, dtype=torch.long)
    for i, length in enumerate(lengths):
        tokens[i, 0], tokens[i, 1:length - 1], tokens[i, length - 1] = BOS_ID, 10 + i, EOS_ID
    return TrainingData(_RowStore(), samples, tokens, batch_size, seed, rank, world), tokens


def _epoch(data):
    data.start_epoch()
    out = []
    while not data.epoch_done():
        feats, tin, tout, n = data.next_batch()
        out.append((feats.region_feats[:, 0, 0].long().tolist(), tin, tout, n))
    data.end_epoch()
    return out


def test_training_data_covers_each_sample_once_with_shifted_padded_tokens():
    data, tokens = _fake_data()
    batches = _epoch(data)
    seen = [i for ids, *_ in batches for i in ids]
    assert sorted(seen) == list(range(11)) and len(batches) == data.steps_per_epoch() == 4
    for ids, tin, tout, _ in batches:
        full = tokens[ids]
        length = int((full != PAD_ID).sum(1).max())
        assert torch.equal(tin, full[:, : length - 1]) and torch.equal(tout, full[:, 1:length])
        assert (tin[:, 0] == BOS_ID).all()
    # seeded: the same seed gives the same order, another seed another, and epochs reshuffle
    again = [ids for ids, *_ in _epoch(_fake_data()[0])]
    assert again == [ids for ids, *_ in batches]
    assert [ids for ids, *_ in _epoch(_fake_data(seed=1)[0])] != again
    assert [ids for ids, *_ in _epoch(data)] != again


def test_training_data_state_dict_resumes_mid_epoch():
    a, _ = _fake_data()
    _epoch(a)
    a.start_epoch()
    a.next_batch()
    state = a.state_dict()
    rest_a = [a.next_batch()[0].region_feats[:, 0, 0].tolist() for _ in range(2)]
    b, _ = _fake_data(seed=123)
    b.load_state_dict(state)
    assert [b.next_batch()[0].region_feats[:, 0, 0].tolist() for _ in range(2)] == rest_a
    c, _ = _fake_data(batch_size=4)
    with pytest.raises(CheckpointError, match="batch_size"):
        c.load_state_dict(state)


def test_training_data_shards_the_same_order_across_ranks():
    full, _ = _fake_data(batch_size=2, world=1)
    r0, _ = _fake_data(batch_size=2, rank=0, world=2)
    r1, _ = _fake_data(batch_size=2, rank=1, world=2)
    e0, e1 = _epoch(r0), _epoch(r1)
    assert len(e0) == len(e1) == r0.steps_per_epoch() == 3
    order = [i for ids, *_ in _epoch(full) for i in ids]
    padded = order + order[:1]                                 # 11 → 12: wrapped to a multiple of the world size
    for step, ((ids0, *_, n0), (ids1, *_, n1)) in enumerate(zip(e0, e1)):
        chunk = padded[4 * step: 4 * step + 4]
        assert ids0 == chunk[0::2] and ids1 == chunk[1::2] and n0 == n1 == len(chunk)


def test_subset_samples_is_seeded_and_ordered():
    samples = [Sample("1.png", i, 0) for i in range(50)]
    a, b = subset_samples(samples, 10, seed=3), subset_samples(samples, 10, seed=3)
    assert a == b and len(a) == 10 and a == sorted(a, key=lambda s: s.object_index)
    assert subset_samples(samples, 10, seed=4) != a
    assert subset_samples(samples, None, seed=0) == samples


# ---------------------------------------------------------------------------------------------------------------
# checkpoints


def test_checkpoint_round_trip_and_corrupt_files(tmp_path):
    path = tmp_path / "x.pt"
    save_checkpoint(path, {"config": {"a": 1}, "model": {"w": torch.arange(3)}})
    assert torch.equal(load_checkpoint(path)["model"]["w"], torch.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.pt", "x.pt.sha256"]   # no temp file left behind
    assert (tmp_path / "x.pt.sha256").read_text().strip() == hashlib.sha256(path.read_bytes()).hexdigest()
    raw = path.read_bytes()
    for name, data in (("truncated", raw[: len(raw) // 2]), ("garbage", b"\x00not a checkpoint" * 10),
                       ("empty", b"")):
        bad = tmp_path / f"{name}.pt"
        bad.write_bytes(data)
        with pytest.raises(CheckpointError, match=f"{name}.pt"):
            load_checkpoint(bad)
    other = tmp_path / "other.pt"
    torch.save({"model": {}}, other)
    with pytest.raises(CheckpointError, match="format"):
        load_checkpoint(other)
    atomic_write_bytes(path, b"replaced")
    assert path.read_bytes() == b"replaced"


# ---------------------------------------------------------------------------------------------------------------
# a tiny run end to end


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    torch.set_num_threads(1)
    profile, data = tiny_job(seed=0)
    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    steps = []
    summary = train_run(profile, "crt", None, 0, run_dir, data,
                        options=TrainOptions(checkpoint_every=5, log_every=2, score_fn=tiny_score, progress=False,
                                             step_hook=lambda step, model: steps.append(step)))
    return profile, data, run_dir, summary, steps


def test_tiny_run_writes_curves_checkpoints_and_summary(tiny_run):
    profile, data, run_dir, summary, steps = tiny_run
    assert summary["steps"] == 3 * 12 == steps[-1] and summary["selection_metric"] == "CIDEr-D"
    assert summary["schedule"]["name"] == "constant" and summary["world_size"] == 1
    loss = [json.loads(line) for line in (run_dir / "curves" / "loss.jsonl").read_text().splitlines()]
    valid = [json.loads(line) for line in (run_dir / "curves" / "valid.jsonl").read_text().splitlines()]
    assert [r["step"] for r in loss] == list(range(2, 37, 2))
    assert loss[-1]["loss"] < 0.6 * loss[0]["loss"]                              # it learns
    # every 16 samples (4 steps of 4) plus the end, which coincides with step 36
    assert [r["step"] for r in valid] == list(range(4, 37, 4))
    best = max(valid, key=lambda r: r["value"])
    assert summary["best_value"] == best["value"] and summary["best_step"] == best["step"] > 4
    best_ckpt = load_checkpoint(run_dir / "best.pt")
    assert best_ckpt["step"] == best["step"] and best_ckpt["selection_metric"] == "CIDEr-D"
    last = load_checkpoint(run_dir / "last.pt")
    assert last["finished"] and last["run_state"]["step"] == 36
    assert set(last["rng"][0]) >= {"python", "numpy", "torch"} and "generator" in last["data"]
    assert last["config"]["model"]["vocab_size"] == len(data.vocab)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["method"] == "crt" and config["schedule"]["name"] == "constant"
    assert profile_from_dict(last["config"]).model == dataclasses.replace(
        profile.model, vocab_size=len(data.vocab), method="crt")


def test_finished_run_returns_its_summary_without_training(tiny_run):
    profile, data, run_dir, summary, _ = tiny_run
    calls = []
    # a longer seed list or another device does not make it another run
    profile = dataclasses.replace(profile, seeds=(0, 1, 2, 3), train=dataclasses.replace(profile.train, device="auto"))
    again = train_run(profile, "crt", None, 0, run_dir, data,
                      options=TrainOptions(score_fn=tiny_score, progress=False,
                                           step_hook=lambda step, model: calls.append(step)))
    assert calls == [] and again["best_value"] == summary["best_value"]


def test_resume_refuses_a_different_configuration(tiny_run):
    profile, data, run_dir, _, _ = tiny_run
    other = dataclasses.replace(profile, train=dataclasses.replace(profile.train, lr=1e-3))
    with pytest.raises(CheckpointError, match=r"last\.pt.*different configuration.*profile"):
        train_run(other, "crt", None, 0, run_dir, data, options=TrainOptions(score_fn=tiny_score, progress=False))
    with pytest.raises(CheckpointError, match="seed"):
        train_run(profile, "crt", None, 1, run_dir, data, options=TrainOptions(score_fn=tiny_score, progress=False))


def test_corrupt_last_checkpoint_is_an_error_not_a_restart(tiny_run, tmp_path):
    profile, data, run_dir, _, _ = tiny_run
    broken = tmp_path / "broken"
    broken.mkdir()
    raw = (run_dir / "last.pt").read_bytes()
    (broken / "last.pt").write_bytes(raw[:1000])
    with pytest.raises(CheckpointError, match=r"broken/last\.pt.*corrupt or truncated"):
        train_run(profile, "crt", None, 0, broken, data, options=TrainOptions(score_fn=tiny_score, progress=False))


def test_evaluate_run_decodes_each_test_object_and_records_decoding(tiny_run):
    profile, data, run_dir, _, _ = tiny_run
    result = evaluate_run(run_dir, "test", data, score_fn=tiny_score, device="cpu")
    keys = {f"{s.image_file}#{i}" for s in data.test for i in range(len(s.objects))}
    assert set(result["predictions"]) == keys and all(result["predictions"].values())
    assert result["decode"] == dataclasses.asdict(profile.decode) and result["decode"]["beam_size"] == 2
    references = {f"{s.image_file}#{i}": o.instructions for s in data.test for i, o in enumerate(s.objects)}
    assert result["metrics"]["CIDEr-D"] == pytest.approx(tiny_score(result["predictions"], references)["CIDEr-D"])
    saved = json.loads((run_dir / "predictions_test.json").read_text())
    assert saved["predictions"] == result["predictions"] and saved["decode"]["beam_size"] == 2
    assert json.loads((run_dir / "metrics_test.json").read_text())["metrics"] == result["metrics"]
    assert result["unit"] == "object" and result["samples"] == len(keys)
    per_instruction = evaluate_run(run_dir, "test", data, score_fn=tiny_score, device="cpu", unit="instruction")
    assert per_instruction["predictions"] == result["predictions"]
    assert per_instruction["samples"] == sum(len(r) for r in references.values())
    saved = json.loads((run_dir / "metrics_test_instruction.json").read_text())
    assert saved["unit"] == "instruction" and saved["metrics"] == per_instruction["metrics"]


def test_noam_schedule_clipping_and_smoothing_in_a_run(tmp_path):
    profile, data = tiny_job(seed=0, images=4)
    profile.train = dataclasses.replace(profile.train, schedule="noam", warmup=3, warmup_fraction=None,
                                        grad_clip=0.5,
                                        label_smoothing=0.1, epochs={"crt": 1})
    summary = train_run(profile, "crt", None, 0, tmp_path / "noam", data,
                        options=TrainOptions(log_every=1, score_fn=tiny_score, progress=False))
    loss = [json.loads(line) for line in (tmp_path / "noam" / "curves" / "loss.jsonl").read_text().splitlines()]
    assert [r["lr"] for r in loss] == [learning_rate(profile.train, r["step"]) for r in loss]
    assert max(r["lr"] for r in loss) == pytest.approx(profile.train.lr) and len(loss) == summary["steps"] == 6
    assert summary["schedule"]["name"] == "noam" and summary["schedule"]["warmup"] == 3
    assert json.loads((tmp_path / "noam" / "config.json").read_text())["schedule"]["name"] == "noam"


def test_per_method_epochs_and_aben_cap():
    cfg = TrainConfig(aben_max_samples=4000)
    assert epochs_for(cfg, "crt") == 10 and epochs_for(cfg, "aben") == 30
    assert max_train_samples(cfg, "aben") == 4000 and max_train_samples(cfg, "crt") is None
    with pytest.raises(ValueError, match="train.epochs"):
        epochs_for(TrainConfig(epochs={"crt": 1}), "sat")


def test_nan_loss_raises_with_the_step(tmp_path):
    profile, data = tiny_job(seed=0, images=4)

    inner = data.store

    class NaNStore:
        feat_dim = inner.feat_dim

        def batch(self, samples):
            b = inner.batch(samples)
            b.region_feats[:] = float("nan")
            return b

    data.store = NaNStore()
    with pytest.raises(FloatingPointError, match="step 1"):
        train_run(profile, "crt", None, 0, tmp_path / "nan", data,
                  options=TrainOptions(score_fn=tiny_score, progress=False))


def test_resolve_device():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            resolve_device("cuda")

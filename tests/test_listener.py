"""The listener: overfits a handful of samples, is seeded, scores runs' predictions, and runs the augmentation
comparison; bad files raise errors naming file and line."""
import json
from pathlib import Path

import pytest
import torch

from crt_core.training.checkpoint import CheckpointError
from crt_core.data.vocab import Vocabulary
from crt_core.experiments.augmentation_study import augmentation_experiment, summarise_augmentation
from crt_core.models.listener import ListenerConfig
from crt_core.training.listener import (examples_from_augmented, listener_accuracy, load_listener, save_listener,
                                        train_listener)
from crt_core.experiments.listener_runs import examples_from_predictions, listener_table, score_run_with_listener
from crt_core.features.listener_batch import examples_from_scenes


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def profile(tmp_path_factory, smoke_dataset):
    from crt_core.config import get_profile

    p = get_profile("smoke")
    p.data.data_root = str(smoke_dataset)
    p.features.cache_dir = str(tmp_path_factory.getbasetemp() / "crt-features")
    return p


@pytest.fixture(scope="module")
def data(profile):
    from crt_core.training import prepare_run_data

    return prepare_run_data(profile)


TINY = ListenerConfig(d_model=32, n_heads=2, d_ff=64, dropout=0.0, epochs=2, batch_size=16)


def test_overfits_a_handful_of_samples(data):
    examples = examples_from_scenes(data.train)[::97][:8]
    assert len({(e.image_file, e.target) for e in examples}) == 8
    cfg = ListenerConfig(d_model=64, n_heads=2, d_ff=128, dropout=0.0, epochs=80, batch_size=8, lr=3e-3)
    listener, losses = train_listener(examples, data.store, data.vocab, cfg)
    acc = listener_accuracy(listener, examples, data.store, data.vocab)
    assert acc["target_accuracy"] == 100.0 and acc["dest_accuracy"] == 100.0, (acc, losses[-3:])
    assert losses[-1] < 0.1 * losses[0]


def test_training_is_seeded(data):
    examples = examples_from_scenes(data.train)[:32]
    a, la = train_listener(examples, data.store, data.vocab, TINY)
    b, lb = train_listener(examples, data.store, data.vocab, TINY)
    assert la == lb
    assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
    c, lc = train_listener(examples, data.store, data.vocab, ListenerConfig(**{**TINY.__dict__, "seed": 1}))
    assert lc != la


def _fake_run(results: Path, data, run_id: str, method: str, pick) -> None:
    run = results / run_id
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"profile": "smoke", "method": method, "condition": "g", "seed": 0}))
    (run / "metrics.json").write_text(json.dumps({"CIDEr-D": 1.0}))
    with open(run / "predictions.jsonl", "w") as f:
        for s in data.test:
            for i, o in enumerate(s.objects):
                f.write(json.dumps({"key": f"{s.image_file}#{i}", "dest_box": o.dest_box,
                                    "prediction": pick(o), "references": o.instructions}) + "\n")


def test_scores_runs_and_tables_them_apart_from_the_paper_metrics(data, tmp_path):
    listener, _ = train_listener(examples_from_scenes(data.train), data.store, data.vocab,
                                 ListenerConfig(d_model=32, n_heads=2, d_ff=64, epochs=3))
    _fake_run(tmp_path, data, "smoke_crt_g_s0", "crt", lambda o: o.instructions[0])
    _fake_run(tmp_path, data, "smoke_sat_g_s0", "sat", lambda o: "move it")
    scored = score_run_with_listener(tmp_path / "smoke_crt_g_s0", listener, data)
    firsts = [e for e in examples_from_scenes(data.test) if e.sentence in
              {o.instructions[0] for s in data.test for o in s.objects}]
    expected = listener_accuracy(listener, examples_from_predictions(tmp_path / "smoke_crt_g_s0" /
                                                                     "predictions.jsonl"), data.store, data.vocab)
    assert scored["listener_target_accuracy"] == expected["target_accuracy"] and firsts
    table = listener_table(tmp_path, "smoke", data=data, listener=listener)
    assert list(table["method"]) == ["crt", "sat"]
    assert "listener_target_accuracy mean" in table and "CIDEr-D mean" not in table
    assert (tmp_path / "smoke_crt_g_s0" / "listener.json").is_file()
    sat = table.set_index("method").loc["sat"]
    # "move it" names neither object nor bin: every object gets the same guess
    assert sat["listener_target_accuracy mean"] <= 100.0 / 3


def test_bad_predictions_file_names_file_and_line(tmp_path):
    path = tmp_path / "predictions.jsonl"
    path.write_text(json.dumps({"key": "1.png#0", "dest_box": "tl", "prediction": "x"}) + "\n" +
                    json.dumps({"key": "1.png#0", "dest_box": "middle", "prediction": "x"}) + "\n")
    with pytest.raises(ValueError, match=r"predictions.jsonl: line 2: field 'dest_box'"):
        examples_from_predictions(path)


def test_saved_listener_refuses_another_vocabulary(data, tmp_path):
    listener, _ = train_listener(examples_from_scenes(data.train)[:16], data.store, data.vocab, TINY)
    save_listener(tmp_path / "l.pt", listener, data.vocab, {})
    again = load_listener(tmp_path / "l.pt", data.vocab)
    assert all(torch.equal(again.state_dict()[k], v) for k, v in listener.state_dict().items())
    with pytest.raises(CheckpointError, match="another vocabulary"):
        load_listener(tmp_path / "l.pt", Vocabulary.build(["a b c"]))


def _augmented_folder(root: Path, data, smoke_dataset) -> Path:
    """A crt-augment-shaped folder: the train images' objects with one sentence for another bin."""
    root.mkdir()
    with open(root / "en.train.jsonl", "w") as f:
        for s in data.train[:3] + data.valid[:1]:
            objs = [{"dest_box": "tl", "bbox": o.bbox.to_json(), "instructions": ["put it in the upper left box"],
                     "generated": {"model": "crt", "source_object": i}} for i, o in enumerate(s.objects)]
            f.write(json.dumps({"image_file": s.image_file, "objects": objs}) + "\n")
    (root / "en.validation.jsonl").write_text((smoke_dataset / "en.validation.jsonl").read_text())
    (root / "image_file").symlink_to(smoke_dataset / "image_file")
    return root


def test_augmentation_experiment(data, smoke_dataset, tmp_path):
    folder = _augmented_folder(tmp_path / "aug", data, smoke_dataset)
    aug = examples_from_augmented(folder, images={s.image_file for s in data.train})
    assert len(aug) == sum(len(s.objects) for s in data.train[:3])          # the valid image is left out
    df = augmentation_experiment(data, folder, seeds=(0, 1), cfg=TINY)
    assert len(df) == 4 and set(df["training set"]) == {"train", "train + CRT-augmented"}
    base = df[df["training set"] == "train"]["train_examples"].iloc[0]
    assert df[df["training set"] != "train"]["train_examples"].iloc[0] == base + len(aug)
    summary = summarise_augmentation(df)
    assert list(summary["seeds"]) == [2, 2] and "test target accuracy std" in summary


def test_augmented_folder_without_generated_key_is_refused(smoke_dataset):
    with pytest.raises(ValueError, match="generated.source_object"):
        examples_from_augmented(smoke_dataset)


def test_augmentation_experiment_arms_and_forked_workers_give_the_same_rows(data, smoke_dataset, tmp_path):
    """Two augmented arms, trained by two forked workers, give exactly the sequential rows; effects compare
    any two arms, paired over seeds."""
    from crt_core.experiments.augmentation_study import augmentation_effect

    folder = _augmented_folder(tmp_path / "aug", data, smoke_dataset)
    arms = {"train + CRT-augmented": folder, "train + reranked": folder}
    one = augmentation_experiment(data, arms, seeds=(0, 1), cfg=TINY).drop(columns="seconds")
    two = augmentation_experiment(data, arms, seeds=(0, 1), cfg=TINY, workers=2).drop(columns="seconds")
    assert len(one) == 6 and one.equals(two)
    effect = augmentation_effect(one, "train + reranked", against="train + CRT-augmented")
    assert effect["arm"] == "train + reranked" and effect["paired seeds"] == 2
    assert effect["test target accuracy difference"] == 0.0          # the same data: the same listeners
    with pytest.raises(ValueError, match="name the arm"):
        augmentation_effect(one)


def test_word_attention_gives_each_object_its_own_reading_and_the_box_free_control_ignores_position():
    import torch

    from crt_core.models.listener import Listener, ListenerConfig

    torch.manual_seed(0)
    tokens = torch.tensor([[4, 5, 6, 7, 0]])
    feats, boxes = torch.randn(1, 3, 8), torch.rand(1, 3, 4)
    mask = torch.tensor([[True, True, False]])
    bins, bin_boxes = torch.randn(1, 4, 8), torch.rand(1, 4, 4)
    net = Listener(10, 8, ListenerConfig(d_model=16, n_heads=2, d_ff=32, dropout=0.0, word_attention=True)).eval()
    target, dest = net(tokens, feats, boxes, mask, bins, bin_boxes)
    assert target.shape == (1, 3) and dest.shape == (1, 4) and torch.isinf(target[0, 2])
    h, words = net.encode_words(tokens)
    per_object = net.object_sentences(torch.randn(1, 3, 16), h, words)             # (1, 3, 16)
    assert per_object.shape == (1, 3, 16) and not torch.allclose(per_object[0, 0], per_object[0, 1])
    blind = Listener(10, 8, ListenerConfig(d_model=16, n_heads=2, d_ff=32, dropout=0.0, object_boxes=False)).eval()
    with torch.no_grad():
        assert torch.equal(blind(tokens, feats, boxes, mask, bins, bin_boxes)[0],
                           blind(tokens, feats, torch.rand(1, 3, 4), mask, bins, bin_boxes)[0])


def test_lookalike_offsets_say_which_side_the_look_alike_is_on():
    import torch

    from crt_core.models.listener import Listener, ListenerConfig, lookalike_offsets

    feats = torch.tensor([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]])      # 0 and 1 look alike; 3 pads
    boxes = torch.tensor([[[0.1, 0.1, 0.2, 0.2], [0.5, 0.1, 0.6, 0.2], [0.3, 0.5, 0.4, 0.6], [0.0, 0.0, 0.0, 0.0]]])
    mask = torch.tensor([[True, True, True, False]])
    out = lookalike_offsets(feats, boxes, mask)                                   # (1, 4, 3)
    assert out.shape == (1, 4, 3) and torch.isfinite(out).all()
    assert out[0, 0, 0] > 0.39 and out[0, 1, 0] < -0.39                           # right of 0, left of 1
    assert abs(float(out[0, 0, 1])) < 1e-6 and float(out[0, 0, 2]) == 1.0        # same row; identical crops
    lonely = lookalike_offsets(feats[:, :1], boxes[:, :1], mask[:, :1])
    assert torch.equal(lonely, torch.tensor([[[0.0, 0.0, -1.0]]]))               # no other object: nothing
    net = Listener(10, 2, ListenerConfig(d_model=16, n_heads=2, d_ff=32, dropout=0.0, lookalike_offsets=True))
    target, _ = net.eval()(torch.tensor([[4, 5, 0]]), feats, boxes, mask, torch.randn(1, 4, 2), torch.rand(1, 4, 4))
    assert target.shape == (1, 4) and torch.isinf(target[0, 3])

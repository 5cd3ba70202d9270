"""``crt augment`` writes for each test object's annotated destination exactly what the run says at test time."""
from __future__ import annotations

import json

import pytest

from crt_core.cli.commands import main
from crt_core.data.loading import load_scenes
from crt_core.errors import UserError
from crt_core.experiments.augment_check import annotated_destination_sentences, compare_with_predictions

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_augmented_test_split_matches_the_runs_test_predictions(smoke_crt_run, smoke_dataset, tmp_path, capsys):
    from crt_core.training import evaluate_run

    decode = json.loads((smoke_crt_run / "config.json").read_text())["profile"]["decode"]
    out = tmp_path / "aug"
    code = main(["augment", "--checkpoint", str(smoke_crt_run), "--data", str(smoke_dataset), "--out", str(out),
                 "--split", "validation", "--beam", str(decode["beam_size"]), "--max-len", str(decode["max_len"]),
                 "--quiet"])
    assert code == 0, capsys.readouterr().err
    scenes = load_scenes(smoke_dataset, "validation")
    predictions = evaluate_run(smoke_crt_run, "test", write=False, device="cpu",
                               score_fn=lambda c, r: {"CIDEr-D": 0.0})["predictions"]
    augmented = annotated_destination_sentences(out / "en.validation.jsonl", scenes)
    report = compare_with_predictions(augmented, predictions, scenes)
    assert report["objects"] > 0 and report["identical_sentences"] == report["objects"], report
    assert report["unique_id_share_augmented"] == report["unique_id_share_predictions"]


def test_a_malformed_augmented_line_names_the_file_and_line(tmp_path, smoke_dataset):
    bad = tmp_path / "en.validation.jsonl"
    bad.write_text('{"image_file": "1.png", "objects": [{"dest_box": "tl"}]}\n', encoding="utf-8")
    with pytest.raises(UserError, match=r"en.validation.jsonl: line 1: not an augmented line"):
        annotated_destination_sentences(bad, load_scenes(smoke_dataset, "validation"))

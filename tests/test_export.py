"""crt export-model: a run as a self-contained model folder that `crt generate` uses without the dataset."""
import json
import shutil

import pytest
import torch

from crt_core.cli import main
from crt_core.export import MANIFEST_FILE, ExportError, export_model, shipped_vocabulary
from tests.conftest import trained_smoke_run


@pytest.fixture(scope="module")
def exported(tmp_path_factory, smoke_dataset):
    run = trained_smoke_run(tmp_path_factory, smoke_dataset)
    out = tmp_path_factory.mktemp("model") / "default"
    assert main(["export-model", str(run), "--out", str(out)]) == 0
    return run, out


def test_export_writes_weights_only_checkpoint_vocab_config_and_card(exported):
    run, out = exported
    assert sorted(p.name for p in out.iterdir()) == ["MODEL_CARD.md", "config.json", "export.json", "model.pt",
                                                     "vocab.json"]
    ckpt = torch.load(out / "model.pt", weights_only=True)            # plain types only
    assert set(ckpt["model"]) == set(torch.load(run / "best.pt", weights_only=True)["model"])
    assert "optimizer" not in ckpt
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert manifest["method"] == "crt" and manifest["vocab_size"] == ckpt["config"]["model"]["vocab_size"]
    card = (out / "MODEL_CARD.md").read_text()
    for section in ("## Data", "## Training", "## Metrics", "## Limits", "## Licence"):
        assert section in card
    metrics = json.loads((run / "metrics_test.json").read_text())["metrics"] if (run / "metrics_test.json").is_file() else None
    if metrics is None:
        assert "none: the run has no metrics.json" in card
    assert json.loads((out / "config.json").read_text())["profile"]["name"] == "smoke"


def test_generate_from_export_needs_no_dataset(exported, tmp_path, monkeypatch, capsys, smoke_dataset):
    _, out = exported
    import crt_core.generate as generate

    def no_rebuild(*args, **kwargs):
        raise AssertionError("the vocabulary must come from the model folder, not the dataset")

    monkeypatch.setattr(generate, "_vocabulary_for", no_rebuild)
    image = tmp_path / "my_scene.png"            # an image in no dataset
    shutil.copy(next((smoke_dataset / "image_file").glob("*.png")), image)
    code = main(["generate", "--checkpoint", str(out / "model.pt"), "--image", str(image), "--target",
                 "40,40,60,50", "--dest", "tr", "--threads", "1"])
    assert code == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln and not ln.startswith("#")]
    assert len(lines) == 1 and lines[0].strip()


def test_shipped_vocabulary_refuses_an_edited_vocab(exported, tmp_path):
    _, out = exported
    copy = tmp_path / "m"
    shutil.copytree(out, copy)
    vocab = json.loads((copy / "vocab.json").read_text())
    vocab["itos"][-1], vocab["itos"][-2] = vocab["itos"][-2], vocab["itos"][-1]
    (copy / "vocab.json").write_text(json.dumps(vocab))
    with pytest.raises(ExportError, match="vocab_sha256"):
        shipped_vocabulary(copy / "model.pt", len(vocab["itos"]))
    with pytest.raises(ExportError, match="vocab_size"):
        shipped_vocabulary(out / "model.pt", len(vocab["itos"]) + 1)
    assert main(["generate", "--checkpoint", str(copy / "model.pt"), "--image", "x.png", "--target", "1,1,5,5",
                 "--dest", "tr"]) == 2


def test_export_of_a_run_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(ExportError, match="best.pt: checkpoint not found"):
        export_model(tmp_path, tmp_path / "out")
    assert main(["export-model", str(tmp_path), "--out", str(tmp_path / "out")]) == 2

"""crt export-model: a run as a self-contained model folder that `crt generate` uses without the dataset."""
import json
import shutil

import pytest
import torch

from crt_core.cli import main
from crt_core.experiments.export import MANIFEST_FILE, ExportError, export_model
from crt_core.experiments.model_folder import shipped_vocabulary
from tests.conftest import trained_smoke_run


@pytest.fixture(scope="module")
def exported(tmp_path_factory, smoke_dataset):
    run = trained_smoke_run(tmp_path_factory, smoke_dataset)
    out = tmp_path_factory.mktemp("model") / "default"
    assert main(["export-model", str(run), "--out", str(out)]) == 0
    return run, out


def test_export_writes_weights_only_checkpoint_vocab_config_and_card(exported):
    run, out = exported
    assert sorted(p.name for p in out.iterdir()) == [".crt-folder.json", "MODEL_CARD.md", "config.json", "export.json",
                                                     "model.pt", "vocab.json"]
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
    import crt_core.experiments.generate as generate

    def no_rebuild(*args, **kwargs):
        raise AssertionError("the vocabulary must come from the model folder, not the dataset")

    monkeypatch.setattr(generate, "vocabulary_for", no_rebuild)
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


def test_float16_storage_halves_the_file_and_records_measured_parity(exported, tmp_path):
    """The default export stores float16 weights (about half of float32's bytes), which load back into a float32
    model; export.json says how many test beam outputs stayed identical, measured at export time."""
    run, out = exported
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert manifest["weights_dtype"] == "float16"
    ckpt = torch.load(out / "model.pt", weights_only=True)
    floats = [v for v in ckpt["model"].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    full = export_model(run, tmp_path / "fp32", weights_dtype="float32")
    assert full["files"]["model.pt"]["bytes"] > 1.8 * manifest["files"]["model.pt"]["bytes"]
    parity = manifest["storage_parity"]
    assert parity["status"] == "ok" and 0 <= parity["identical"] <= parity["queries"] > 0
    assert full["storage_parity"]["identical"] == full["storage_parity"]["queries"]     # float32: exactly equal
    assert f"{parity['identical']} of {parity['queries']}" in (out / "MODEL_CARD.md").read_text()
    from crt_core.training import load_run_model

    model, _, _ = load_run_model(out / "model.pt")
    assert all(p.dtype == torch.float32 for p in model.parameters())
    with pytest.raises(ExportError, match="weights dtype"):
        export_model(run, tmp_path / "bad", weights_dtype="int8")


def test_the_shipped_default_model_generates_without_training(tmp_path, capsys):
    """Right after `make setup`: the committed models/default/model.pt writes an instruction for an image in no
    dataset (a 640×480 test card here), with no training and no data."""
    import numpy as np
    from PIL import Image

    from crt_core.paths import resolve

    shipped = resolve("models/default/model.pt")
    if not shipped.is_file():
        pytest.skip("models/default/model.pt is not in this checkout (make paper / crt export-model writes it)")
    pixels = np.random.default_rng(0).integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    pixels[200:300, 250:380] = (30, 90, 200)                   # a blue block as the target
    Image.fromarray(pixels).save(tmp_path / "card.png")
    code = main(["generate", "--checkpoint", str(shipped), "--image", str(tmp_path / "card.png"), "--target",
                 "250,200,130,100", "--dest", "tr", "--threads", "1", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sentences"] and all(s.strip() for s in out["sentences"])


def test_make_paper_ships_variant_best_and_its_card_says_what_it_adds(tmp_path, exported):
    from crt_core.config import get_profile
    from crt_core.experiments.export import model_card, shipped_run

    assert shipped_run("default", tmp_path).name == "default_crt-best_g_s0"
    assert shipped_run("smoke", tmp_path).name == "smoke_crt-best_g_s0"
    assert shipped_run("paper", tmp_path).name in ("paper_crt-best_g_s0", "paper_crt_g_s0")
    profile = get_profile("smoke")
    manifest = {"source_run": "results/runs/smoke_crt-best_g_s0", "vocab_size": 10, "variant": "best",
                "metrics_file": "metrics.json"}
    card = model_card(profile, {"step": 1}, manifest, {"BLEU4": 30.0, "unique_id_share": 33.3}, {}, {})
    assert "## What it adds to the paper's CRT" in card and "Variant `best`" in card
    assert "crt export-model results/runs/smoke_crt_g_s0 --out models/faithful" in card
    assert f"searched again with {profile.decode.plan_widen_to} beams" in card
    assert "| 33.3 |" in card                                   # the look-alike row quotes the run's own number
    faithful = model_card(profile, {"step": 1}, dict(manifest, variant=None), {"BLEU4": 30.0}, {}, {})
    assert "What it adds" not in faithful
    run, out = exported                                          # a faithful run's card: no variant section
    assert "What it adds" not in (out / "MODEL_CARD.md").read_text()

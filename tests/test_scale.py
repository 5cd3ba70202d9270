"""The paper profile's dry run and scale report at tiny scale, the GPU check's no-CUDA exit, and memory safety:
the feature cache is saved and loaded without a copy of its payload in memory; beam search over a split batches."""
import json
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest
import torch

from crt_core.cli import main

REPO = Path(__file__).resolve().parents[1]
TINY = ["data.image_width=160", "data.image_height=128", "features.crop_size=32", "features.grid_size=[64,64]",
        "model.d_model=16", "model.n_heads=2", "model.n_enc_layers=1", "model.n_dec_layers=1", "model.d_ff=32",
        "model.lstm.hidden_dim=16", "model.lstm.att_dim=16", "model.lstm.embed_dim=16", "decode.max_len=8"]


def test_dry_run_every_stage_and_report(tmp_path, one_torch_thread, capsys):
    report_dir = tmp_path / "report"
    args = ["reproduce", "--profile", "paper", "--dry-run", "--steps", "2", "--images", "4", "--work",
            str(tmp_path / "work"), "--report-dir", str(report_dir)]
    for item in TINY:
        args += ["--set", item]
    assert main(args) == 0
    report = json.loads((report_dir / "scale_report.json").read_text())
    names = [s["name"] for s in report["stages"]]
    assert names[0].startswith("data") and names[1].startswith("features: extract")
    assert [n.split(":")[0] for n in names if n.startswith("run ")] == ["run crt", "run ort", "run sat", "run aben"]
    assert names[-2:] == ["tables", "export model (CRT g seed 0)"]
    assert report["features_provenance"]["backbone"] == "resnet50" and report["features_provenance"]["random"]
    assert report["stages"][1]["info"]["cache_bytes"] > 0 and report["stages"][2]["info"]["cache_hit"] is True
    for s in report["stages"]:
        assert s["seconds"] >= 0 and s["peak_rss_mb"] > 0
    for method, p in report["projected_full_runs"].items():
        assert p["measured_on"] == "CPU-measured" and p["projected_hours"] > 0
        assert p["steps_per_epoch"] >= 1 and p["epoch_cap"] == {"crt": 10, "ort": 20, "sat": 20, "aben": 30}[method]
    assert report["projected_full_runs"]["aben"]["train_samples"] <= 4000
    assert report["projected_grid"]["runs"] == 50
    run = tmp_path / "work" / "runs" / "paper_crt_g_s0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 2 and summary["stop_reason"] == "max_steps"
    metrics = json.loads((run / "metrics.json").read_text())
    assert len(json.loads(json.dumps(metrics))) and (run / "predictions.jsonl").read_text().count("\n") == \
        report["split_counts"]["test"]["objects"]           # beam search covered the whole test split
    assert (tmp_path / "work" / "model" / "model.pt").is_file()
    md = (report_dir / "scale_report.md").read_text()
    assert "CPU-measured" in md and "RANDOM weights" in md
    assert "Scale report" in capsys.readouterr().out


def test_dry_run_needs_the_paper_profile(tmp_path):
    assert main(["reproduce", "--profile", "smoke", "--dry-run", "--work", str(tmp_path)]) == 2


def test_paper_scale_synth_sizes(tmp_path):
    from crt_core.config import paper_scale_data

    cfg = paper_scale_data()
    assert (cfg.train_images, cfg.test_images, cfg.image_width, cfg.image_height) == (1160, 20, 1245, 982)
    assert paper_scale_data(8).test_images == 2
    with pytest.raises(ValueError, match="--images"):
        paper_scale_data(2)
    assert main(["data", "synth", "--out", str(tmp_path / "d"), "--images", "3", "--width", "200", "--height",
                 "160", "--quiet"]) == 0
    from PIL import Image

    lines = (tmp_path / "d" / "en.train.jsonl").read_text().splitlines()
    assert len(lines) == 2 and len((tmp_path / "d" / "en.validation.jsonl").read_text().splitlines()) == 1
    first = json.loads(lines[0])["image_file"]
    assert Image.open(tmp_path / "d" / "image_file" / first).size == (200, 160)


def test_gpu_check_without_cuda_says_so_and_exits_0():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = subprocess.run([sys.executable, str(REPO / "data_scripts" / "gpu_check.py")], capture_output=True,
                         text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "no CUDA" in out.stdout


def _store(n_images: int, n_obj: int = 6, dim: int = 256):
    from crt_core.features.cache import FeatureStore, ImageFeatures
    from crt_core.data.records import BBox, DEST_CODES, Scene, SceneObject

    g = torch.Generator().manual_seed(0)
    images, scenes = {}, []
    for k in range(n_images):
        name = f"{k}.png"
        images[name] = ImageFeatures(width=64, height=48, object_feats=torch.randn(n_obj, dim, generator=g),
                                     object_boxes=torch.rand(n_obj, 4, generator=g),
                                     bin_feats=torch.randn(4, dim, generator=g), bin_boxes=torch.rand(4, 4, generator=g),
                                     grid=torch.randn(2, 2, dim, generator=g).half())
        scenes.append(Scene(image_file=name, objects=[SceneObject(BBox(1, 1, 5, 5), DEST_CODES[i % 4], ["move it"])
                                                      for i in range(n_obj)]))
    return FeatureStore(images, scenes, max_context=4, provenance={"feat_dim": dim})


def test_feature_cache_streams_to_and_from_disk(tmp_path):
    """A few hundred images: saving and loading never hold a copy of the file in Python memory (the old
    BytesIO/read_bytes path held two or three)."""
    from crt_core.features.cache import read_payload, save_store

    store = _store(300, dim=1024)                             # ~15 MB: well above the 1 MB read chunk
    path = tmp_path / "f.crtfeat"
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        save_store(store, path, "k" * 64)
        save_peak = tracemalloc.get_traced_memory()[1]
        size = path.stat().st_size
        tracemalloc.reset_peak()
        obj = read_payload(path, "k" * 64)
        load_peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert size > 10_000_000
    assert save_peak < 0.25 * size and load_peak < 0.25 * size, (save_peak, load_peak, size)
    assert torch.equal(obj["images"]["7.png"]["object_feats"], store.images["7.png"].object_feats)


def test_beam_search_over_a_split_batches_itself(monkeypatch):
    import crt_core.decoding.plan as decoding     # beam_decode's own binding of beam_search (validation decodes there)
    from crt_core.config import DecodeConfig, ModelConfig
    from crt_core.data.vocab import Vocabulary
    from crt_core.models import build_model
    from crt_core.training import generate_sentences, object_queries

    store = _store(30, n_obj=5, dim=16)                       # 150 queries
    vocab = Vocabulary.build(["move it to the box"], min_freq=1)
    model = build_model(ModelConfig(feat_dim=16, d_model=16, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=32,
                                    vocab_size=len(vocab), max_regions=6))
    sizes, real = [], decoding.beam_search

    def spy(model, feats, **kw):
        sizes.append(feats.region_feats.shape[0])
        return real(model, feats, **kw)

    monkeypatch.setattr(decoding, "beam_search", spy)
    out = generate_sentences(model, store, vocab, object_queries(list(store.scenes.values())),
                             DecodeConfig(beam_size=3, max_len=6), torch.device("cpu"), batch_size=64)
    assert sizes == [64, 64, 22] and len(out) == 150

"""Every kind of checkpoint the project makes works with every command that takes one.

The kinds: the faithful CRT, variant best (signed geometry, position, relations, spatial plan and source bin: every
add-on a decoder must feed), ORT, SAT, ABEN, and an exported model folder (``crt export-model``, as
``models/default/`` ships). The commands: ``crt generate`` (greedy, beam, ``--rerank``), ``crt augment``,
``crt evaluate`` and ``crt export-model``. Runs are a few optimiser steps of the smoke profile: what is checked is
that each command accepts each kind and writes what it promises, not how good the sentences are.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from crt_core.cli.commands import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# kind -> (method, variant); "exported" is variant best's run exported to a model folder
RUN_KINDS = {"crt": ("crt", ""), "crt-best": ("crt", "best"), "ort": ("ort", ""), "sat": ("sat", ""),
             "aben": ("aben", "")}
KINDS = (*RUN_KINDS, "exported")
TINY_LISTENER = dict(d_model=32, n_heads=2, d_ff=64, dropout=0.0, epochs=1, batch_size=32)


@pytest.fixture(scope="module")
def smoke_profile(tmp_path_factory, smoke_dataset):
    from crt_core.config import get_profile

    profile = get_profile("smoke")
    profile.data.data_root = str(smoke_dataset)
    profile.features.cache_dir = str(tmp_path_factory.getbasetemp() / "crt-features")   # shared with conftest
    profile.train.max_steps = 3
    return profile


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, smoke_profile) -> dict[str, Path]:
    """kind -> what ``--checkpoint`` (or ``crt evaluate``'s RUN) names: a run folder, or the exported folder."""
    from crt_core.experiments.variants import variant_profile
    from crt_core.training import TrainOptions, prepare_run_data, train_run

    base = tmp_path_factory.mktemp("kinds")
    data = prepare_run_data(smoke_profile)
    out = {}
    for kind, (method, variant) in RUN_KINDS.items():
        out[kind] = base / kind
        train_run(variant_profile(smoke_profile, variant), method, None, 0, out[kind], data=data,
                  options=TrainOptions(progress=False, device="cpu"))
    assert main(["export-model", str(out["crt-best"]), "--out", str(base / "exported")]) == 0
    out["exported"] = base / "exported"
    return out


@pytest.fixture(scope="module")
def rerank_listener(tmp_path_factory, smoke_profile) -> Path:
    from crt_core.models.listener import ListenerConfig
    from crt_core.training import prepare_run_data
    from crt_core.training.listener import train_rerank_listener

    path = tmp_path_factory.mktemp("listener") / "rerank_listener.pt"
    train_rerank_listener(prepare_run_data(smoke_profile), ListenerConfig(seed=1, **TINY_LISTENER), out_path=path)
    return path


def _query(dataset: Path) -> list[str]:
    line = json.loads((dataset / "en.validation.jsonl").read_text(encoding="utf-8").splitlines()[0])
    b = line["objects"][0]["bbox"]
    return ["--image", str(dataset / "image_file" / line["image_file"]),
            "--target", f"{b['x']},{b['y']},{b['width']},{b['height']}", "--dest", "br"]


def _ok(capsys, argv: list[str]) -> str:
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


@pytest.mark.parametrize("kind", KINDS)
def test_generate_greedy_beam_and_reranked(kind, checkpoints, rerank_listener, smoke_dataset, capsys):
    base = ["generate", "--checkpoint", str(checkpoints[kind]), *_query(smoke_dataset), "--json", "--max-len", "12"]
    for extra in ([], ["--beam", "3"], ["--rerank", str(rerank_listener), "--rerank-k", "2",
                                        "--rerank-samples", "1"]):
        result = json.loads(_ok(capsys, base + extra))
        assert len(result["sentences"]) == 1 and isinstance(result["sentences"][0], str)


@pytest.mark.parametrize("kind", KINDS)
def test_augment(kind, checkpoints, smoke_dataset, tmp_path, capsys):
    out = tmp_path / "aug"
    _ok(capsys, ["augment", "--checkpoint", str(checkpoints[kind]), "--data", str(smoke_dataset), "--out", str(out),
                 "--num", "2", "--max-images", "1", "--max-len", "12", "--quiet"])
    summary = json.loads((out / "augment.json").read_text(encoding="utf-8"))
    assert summary["images"] == 1 and summary["queries"] > 0 and summary["generated"] == 2 * summary["queries"]
    assert (out / "en.train.jsonl").is_file() and (out / "en.validation.jsonl").is_file()


@pytest.mark.parametrize("kind", RUN_KINDS)
def test_evaluate(kind, checkpoints, tmp_path, capsys):
    _ok(capsys, ["evaluate", str(checkpoints[kind]), "--split", "valid", "--out", str(tmp_path / "eval")])
    metrics = json.loads((tmp_path / "eval" / "metrics_valid.json").read_text(encoding="utf-8"))
    assert {"BLEU4", "CIDEr-D"} <= set(metrics["metrics"]) and metrics["samples"] > 0


@pytest.mark.parametrize("kind", RUN_KINDS)
def test_export_then_generate_from_the_folder(kind, checkpoints, smoke_dataset, tmp_path, capsys):
    out = tmp_path / "model"
    _ok(capsys, ["export-model", str(checkpoints[kind]), "--out", str(out)])
    manifest = json.loads((out / "export.json").read_text(encoding="utf-8"))
    assert manifest["method"] == RUN_KINDS[kind][0] and (manifest["variant"] or "") == RUN_KINDS[kind][1]
    result = json.loads(_ok(capsys, ["generate", "--checkpoint", str(out), *_query(smoke_dataset), "--json",
                                     "--max-len", "12"]))
    assert len(result["sentences"]) == 1

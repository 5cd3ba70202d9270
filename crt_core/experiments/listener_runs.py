"""The evaluation listener over the runs: trained once per profile on the train split's references
(``results/listener/<profile>/listener.pt`` and ``report.json``), then used to score every run's test predictions
(its own ``listener.json`` per run and its own table, kept apart from the paper's metrics). Its accuracy on the test
references is a reference point, not a ceiling: the listener reads the canonical colour-and-category descriptions
the models write better than the references' several annotator styles and spatial expressions, so a generated
sentence can score above the references."""
from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd

from crt_core.config import get_profile
from crt_core.data.records import ref_key
from crt_core.errors import InputNotFound, UnknownKey
from crt_core.evaluation.disambiguation import spatial_lookalike_references
from crt_core.evaluation.object_scores import predictions_sha256
from crt_core.evaluation.predictions import load_predictions
from crt_core.experiments.results import aggregate, load_results
from crt_core.features.listener_batch import ListenerExample, examples_from_scenes
from crt_core.models.listener import Listener, ListenerConfig
from crt_core.paths import atomic_write_text, resolve
from crt_core.training import prepare_run_data
from crt_core.training.checkpoint import CheckpointError
from crt_core.training.listener import (chance_accuracy, listener_accuracy, load_listener, save_listener,
                                        train_listener, vocab_hash)


def examples_from_predictions(path: str | Path) -> list[ListenerExample]:
    """A run's ``predictions.jsonl`` (``{"key": "<image>#<object>", "dest_box", "prediction"}`` per line), read
    and checked by :func:`crt_core.evaluation.predictions.load_predictions`."""
    out = []
    for key, row in load_predictions(path, required=("dest_box", "prediction")).items():
        image_file, obj = key.rsplit("#", 1)
        out.append(ListenerExample(image_file, int(obj), row["dest_box"], row["prediction"]))
    return out


def listener_dir(profile_name: str, root: str | Path = "results/listener") -> Path:
    return resolve(root) / profile_name


def load_or_train_listener(profile: Any, data: Any = None, cfg: ListenerConfig | None = None,
                           out_dir: str | Path | None = None, progress: bool = False
                           ) -> tuple[Listener, dict[str, Any]]:
    """The profile's listener: loaded from ``out_dir`` (default ``results/listener/<profile>``) when it was
    trained with this config and vocabulary, else trained on the train split and saved with a report of its
    accuracy on the valid and test references and chance."""

    cfg = cfg or ListenerConfig()
    data = data if data is not None else prepare_run_data(profile)
    out = Path(out_dir) if out_dir is not None else listener_dir(profile.name)
    ckpt_path, report_path = out / "listener.pt", out / "report.json"
    if ckpt_path.is_file() and report_path.is_file():
        report = json.loads(report_path.read_text(encoding="utf-8"))
        saved = {**asdict(ListenerConfig()), **(report.get("config") or {})}   # fields added later: defaults
        if saved == asdict(cfg) and report.get("vocab_sha") == vocab_hash(data.vocab):
            try:
                return load_listener(ckpt_path, data.vocab), report
            except CheckpointError:
                pass
    t0 = time.perf_counter()
    train_ex = examples_from_scenes(data.train)
    listener, losses = train_listener(train_ex, data.store, data.vocab, cfg, progress=progress)
    test_ex = examples_from_scenes(data.test)
    report = {"profile": profile.name, "config": asdict(cfg), "vocab_sha": vocab_hash(data.vocab),
              "trained_on": "train split reference instructions", "train_examples": len(train_ex),
              "train_seconds": round(time.perf_counter() - t0, 2), "epoch_losses": [round(v, 4) for v in losses],
              "train": listener_accuracy(listener, train_ex, data.store, data.vocab),
              "valid": listener_accuracy(listener, examples_from_scenes(data.valid), data.store, data.vocab),
              "test_references": listener_accuracy(listener, test_ex, data.store, data.vocab),
              "chance_test": chance_accuracy(test_ex, data.store),
              "note": "test_references: the listener's accuracy on the human test instructions, a reference "
                      "point for scoring generated sentences (not a ceiling: generated sentences can score above)"}
    out.mkdir(parents=True, exist_ok=True)
    save_listener(ckpt_path, listener, data.vocab, {"report": "report.json"})
    atomic_write_text(report_path, json.dumps(report, indent=1, sort_keys=True))
    return listener, report


def spatial_lookalike_examples(scenes: Any) -> list[ListenerExample]:
    """Listener examples of the references of look-alike targets that carry a spatial expression
    (:func:`crt_core.evaluation.disambiguation.spatial_lookalike_references`): a reward listener must pick their
    target far more often than a listener that cannot tell where objects are."""
    return [ListenerExample(scene.image_file, i, scene.objects[i].dest_box, text)
            for scene, i, text in spatial_lookalike_references(scenes)]


def run_examples(run_dir: Path, data: Any) -> list[ListenerExample]:
    """A run's ``predictions.jsonl`` as listener examples, each key checked against the test split of ``data``
    (:class:`UnknownKey` naming the file and the first unknown key)."""
    path = run_dir / "predictions.jsonl"
    if not path.is_file():
        raise InputNotFound(f"{path}: not found (the run has not been evaluated)")
    examples = examples_from_predictions(path)
    known = {ref_key(s.image_file, i) for s in data.test for i in range(len(s.objects))}
    unknown = [ref_key(e.image_file, e.target) for e in examples if ref_key(e.image_file, e.target) not in known]
    if unknown:
        raise UnknownKey(f"{path}: field 'key': {len(unknown)} prediction(s) name an (image, object) not in the "
                         f"test split, e.g. {unknown[0]!r}: the run was tested on other data")
    return examples


def check_runs_for_listener(results_dir: str | Path, profile: Any, data: Any) -> None:
    """Every finished run of ``profile`` in ``results_dir`` has predictions the listener can score: checked before
    a listener is trained."""
    results_dir = resolve(results_dir)
    runs = load_results(results_dir, profile.name)
    for run_id in ([] if runs.empty else runs["run_id"]):
        run_examples(results_dir / run_id, data)


def score_run_with_listener(run_dir: str | Path, listener: Listener, data: Any) -> dict[str, Any]:
    """Listener accuracy on one run's generated test sentences (``predictions.jsonl``): is each sentence
    specific enough to pick its target and its bin? ×100."""
    run_dir = Path(run_dir)
    path = run_dir / "predictions.jsonl"
    result = listener_accuracy(listener, run_examples(run_dir, data), data.store, data.vocab)
    return {"run_id": run_dir.name, "predictions_sha256": predictions_sha256(path),     # a later change is seen
            **{f"listener_{k}" if k != "n" else k: v for k, v in result.items()}}


def listener_table(results_dir: str | Path, profile: Any, data: Any = None, listener: Listener | None = None,
                   cfg: ListenerConfig | None = None) -> Any:
    """Listener accuracies per method and condition (mean ± std over seeds, ddof 1), kept apart from the
    paper's metrics, with the listener's accuracy on the test references and chance as extra rows. Each run's numbers
    are also written to ``RUN/listener.json``."""


    profile = get_profile(profile) if isinstance(profile, str) else profile
    results_dir = resolve(results_dir)
    runs = load_results(results_dir, profile.name)
    if runs.empty:
        return pd.DataFrame()
    data = data if data is not None else prepare_run_data(profile)
    check_runs_for_listener(results_dir, profile, data)
    report: dict[str, Any] = {}
    if listener is None:
        listener, report = load_or_train_listener(profile, data, cfg)
    rows = []
    for _, run in runs.iterrows():
        scored = score_run_with_listener(results_dir / run["run_id"], listener, data)
        atomic_write_text(results_dir / run["run_id"] / "listener.json", json.dumps(scored, indent=1))
        rows.append({"method": run["method"], "condition": run["condition"], "seed": run["seed"], **scored})
    metrics = ("listener_target_accuracy", "listener_dest_accuracy", "listener_both_accuracy")
    table = aggregate(pd.DataFrame(rows), metrics)
    keep = ["method", "condition", "n"] + [f"{m} {s}" for m in metrics for s in ("mean", "std")]
    table = table[keep]
    extra = []
    if "test_references" in report:
        ref = report["test_references"]
        extra.append({"method": "test references (human instructions)", "condition": "-", "n": 1,
                      **{f"listener_{k}_accuracy mean": ref[f"{k}_accuracy"] for k in ("target", "dest", "both")}})
        ch = report["chance_test"]
        extra.append({"method": "chance", "condition": "-", "n": 1,
                      "listener_target_accuracy mean": ch["target_accuracy"],
                      "listener_dest_accuracy mean": ch["dest_accuracy"]})
    return pd.concat([table, pd.DataFrame(extra)], ignore_index=True) if extra else table

"""A finished run on a split: restore its checkpoint, beam-search one sentence per (image, object), score it in the
object or the instruction unit (:mod:`crt_core.evaluation.units`).
"""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from crt_core.config import DecodeConfig, Profile
from crt_core.data.splits import references_of, samples_of
from crt_core.evaluation.metrics import score
from crt_core.evaluation.units import check_unit, score_in_unit
from crt_core.models import build_model
from crt_core.models.base import CaptionModel
from crt_core.folders import claim_folder
from crt_core.paths import atomic_write_text, display_path
from crt_core.stage_timing import RUN_STAGE_FILE
from crt_core.training.checkpoint import CheckpointError, load_checkpoint
from crt_core.training.distributed import resolve_device
from crt_core.training.feeder import RunData, max_train_samples, prepare_run_data, subset_samples
from crt_core.training.run_config import data_fingerprint, profile_from_dict
from crt_core.training.validation import ScoreFn, generate_sentences, object_queries


def load_run_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[CaptionModel, Profile, dict]:
    """A model restored from ``best.pt``/``last.pt`` → (model in eval mode, run profile, checkpoint)."""
    ckpt = load_checkpoint(path, map_location="cpu")
    profile = profile_from_dict(ckpt["config"], where=f"{path}: field 'config'")
    model = build_model(profile.model)
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as err:
        raise CheckpointError(f"{path}: field 'model' does not fit the saved config ({err})") from None
    return model.to(device).eval(), profile, ckpt


def check_data_fingerprint(path: Path, ckpt: dict[str, Any], data: RunData, profile: Profile) -> None:
    """The data a checkpoint meets is the data it was trained on: the fingerprint of its training samples and
    vocabulary (:func:`~crt_core.training.run_config.data_fingerprint`), as resuming and ``crt generate`` check.
    :class:`CheckpointError` naming the field when the dataset changed since (decoding would use another
    vocabulary and score silently different numbers)."""
    run_config = ckpt.get("run_config") or {}
    saved = run_config.get("data_fingerprint")
    if saved is None:
        return
    samples = subset_samples(samples_of(data.train), max_train_samples(profile.train, profile.model.method),
                             int(run_config.get("seed", 0)))
    here = data_fingerprint(samples, data.vocab)
    if here != saved:
        raise CheckpointError(f"{path}: field 'run_config.data_fingerprint': {saved} does not match {here} of the "
                              f"data at {display_path(profile.data.data_root)} (its training split or vocabulary "
                              f"changed since the run was trained); evaluate on the data it was trained on, or "
                              f"retrain the run")


def evaluate_run(run_dir: str | Path, split: str = "test", data: RunData | None = None, *,
                 checkpoint: str = "best.pt", decode: DecodeConfig | None = None, score_fn: ScoreFn | None = None,
                 device: str | None = None, batch_size: int = 64, write: bool = True,
                 out_dir: str | Path | None = None, unit: str = "object") -> dict[str, Any]:
    """Decode ``split`` with the run's checkpoint (beam search per ``DecodeConfig``) and score it in the
    scoring ``unit`` (``object`` | ``instruction``, :mod:`crt_core.evaluation.units`).

    Returns ``{"split", "checkpoint", "step", "decode", "predictions": {ref_key: sentence}, "metrics": {...},
    "unit", "samples", "spice_status"}`` and, with ``write``, saves ``predictions_<split>.json`` and
    :func:`metrics_file_name` (``metrics_<split>.json``; ``metrics_<split>_instruction.json`` in the instruction
    unit) in ``out_dir`` (default: the checkpoint's folder, so ``checkpoint`` from another run never writes into
    ``run_dir``). ``score_fn`` defaults to every metric of ``crt_core.evaluation.metrics.score``.
    """
    run_dir = Path(run_dir)
    check_unit(unit)
    if write and out_dir is not None and Path(out_dir).resolve() != (run_dir / checkpoint).parent.resolve():
        claim_folder(out_dir, "evaluation", "--out",        # before any decoding: ours, new or empty
                     legacy=lambda f: any(f.glob("metrics_*.json")) or any(f.glob("predictions_*.json")))
    dev = resolve_device(device or "auto")
    model, profile, ckpt = load_run_model(run_dir / checkpoint, device=dev)
    decode = decode or profile.decode
    if data is None:
        data = prepare_run_data(profile, device=str(dev))
    check_data_fingerprint(run_dir / checkpoint, ckpt, data, profile)
    scenes = data.scenes(split)
    if not scenes:
        raise ValueError(f"split {split!r} is empty")
    predictions = generate_sentences(model, data.store, data.vocab, object_queries(scenes), decode, dev,
                                     batch_size=batch_size, beam=True,
                                     autocast_bf16=bool(profile.train.bf16 and dev.type == "cuda"))
    references = references_of(scenes)
    if score_fn is None:
        score_fn = score
    scored = score_in_unit(predictions, references, unit, score_fn)
    samples, spice_status = scored.pop("samples"), scored.pop("spice_status")

    out = {"run_dir": display_path(run_dir), "split": split, "checkpoint": checkpoint, "step": ckpt.get("step"),
           "decode": asdict(decode), "predictions": predictions, "unit": unit, "samples": samples,
           "metrics": {k: v for k, v in scored.items() if v is not None or k == "SPICE"},
           "spice_status": spice_status,
           "selection_metric": ckpt.get("selection_metric")}
    if write:
        target = Path(out_dir) if out_dir is not None else (run_dir / checkpoint).parent
        atomic_write_text(target / f"predictions_{split}.json",
                          json.dumps({k: out[k] for k in ("split", "checkpoint", "step", "decode", "predictions")},
                                     indent=1, sort_keys=True))
        atomic_write_text(target / metrics_file_name(split, unit),
                          json.dumps({k: v for k, v in out.items() if k != "predictions"}, indent=1,
                                     sort_keys=True))
    return out


def metrics_file_name(split: str, unit: str = "object") -> str:
    """``metrics_test.json`` (object unit) or ``metrics_test_instruction.json`` (instruction unit)."""
    return f"metrics_{split}.json" if unit == "object" else f"metrics_{split}_{unit}.json"


STALE_ON_RESTART = ("summary.json", "metrics.json", "predictions.jsonl", "metrics_*.json", "predictions_*.json",
                    RUN_STAGE_FILE)


def remove_stale_outputs(run_dir: str | Path) -> list[str]:
    """What a restarted run must not leave behind: outputs of the previous run (``metrics_test.json`` ...)."""
    removed = []
    for pattern in STALE_ON_RESTART:
        for path in Path(run_dir).glob(pattern):
            path.unlink()
            removed.append(path.name)
    return removed

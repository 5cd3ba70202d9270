"""A run's configuration as plain data: the profile round trip, the model config of a run and the fingerprints
that resuming and reusing a run compare.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from crt_core.config import DataConfig, DecodeConfig, FeatureConfig, ModelConfig, Profile, TrainConfig
from crt_core.model_config import nested_model_dict
from crt_core.data.records import Sample
from crt_core.data.vocab import Vocabulary
from crt_core.training.checkpoint import CheckpointError
from crt_core.training.feeder import RunData
from crt_core.training.runlock import LOCK_NAME


def json_normal(obj: Any) -> Any:
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def dataclass_from_dict(cls: type, values: Mapping[str, Any], where: str) -> Any:
    """``cls`` from its ``asdict`` form: JSON lists become tuples where ``cls`` has tuples, a group (a field whose
    default is a dataclass, such as ``ModelConfig.crt``) is read from its own object, and absent fields keep their
    defaults (a config saved before they existed). ValueError naming ``where`` for an unknown field."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown} for {cls.__name__}")
    defaults = cls()
    kwargs = {}
    for key, value in values.items():
        default = getattr(defaults, key)
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        elif dataclasses.is_dataclass(default):
            if not isinstance(value, Mapping):
                raise ValueError(f"{where}.{key}: expected an object of {type(default).__name__}'s fields, got "
                                 f"{value!r}")
            value = dataclass_from_dict(type(default), value, f"{where}.{key}")
        kwargs[key] = value
    return cls(**kwargs)


def model_config_from_dict(saved: Mapping[str, Any], where: str = "model") -> ModelConfig:
    """A saved ``model`` config, flat (written before ModelConfig's groups) or nested, as a ModelConfig
    (:func:`crt_core.model_config.nested_model_dict`)."""
    try:
        nested = nested_model_dict(saved)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    return dataclass_from_dict(ModelConfig, nested, where)


def _with_legacy_context(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """A run saved before detector-style context existed used the other annotated objects, nearest first."""
    return {"context": "annotated_nearest", **data}


def profile_from_dict(d: Mapping[str, Any], where: str = "profile") -> Profile:
    """Inverse of ``Profile.to_dict`` (lists from JSON become tuples where the config has tuples); a model config
    saved flat, before its groups, is read too (:func:`model_config_from_dict`)."""
    try:
        return Profile(name=d["name"],
                       data=dataclass_from_dict(DataConfig, _with_legacy_context(d["data"]), f"{where}.data"),
                       features=dataclass_from_dict(FeatureConfig, d["features"], f"{where}.features"),
                       model=model_config_from_dict(d["model"], f"{where}.model"),
                       train=dataclass_from_dict(TrainConfig, d["train"], f"{where}.train"),
                       decode=dataclass_from_dict(DecodeConfig, d["decode"], f"{where}.decode"),
                       seeds=tuple(d.get("seeds", (0,))))
    except KeyError as err:
        raise ValueError(f"{where}: missing field {err}") from None


def run_model_config(profile: Profile, method: str, streams: Sequence[str] | None, data: RunData) -> ModelConfig:
    """The profile's ModelConfig with the run's method, its real streams, the method's recipe and the data's
    vocabulary size (and feature size when the store states one).

    ``streams`` applies to CRT only (None = the profile's). The baselines get what they really see, so their
    record is true: ORT the context regions with ORT's own displacement variant (its released code), SAT no
    region stream (the whole-image grid), ABEN the target (its crop, plus the grid)."""
    feat_dim = getattr(data.store, "feat_dim", None) or profile.model.feat_dim
    return dataclasses.replace(profile.model, method=method, vocab_size=len(data.vocab), feat_dim=int(feat_dim),
                               **method_recipe(profile, method, streams))


def method_recipe(profile: Profile, method: str, streams: Sequence[str] | None) -> dict[str, Any]:
    """The ModelConfig fields a method sets for itself, whatever the data: its streams and, for ORT, its own
    displacement variant."""
    if method == "crt":
        return {"streams": tuple(streams) if streams is not None else tuple(profile.model.streams)}
    if method == "ort":
        return {"streams": ("context",), "displacement_variant": "ort"}   # a shared field, not a CRT add-on
    if method == "sat":
        return {"streams": ()}
    if method == "aben":
        return {"streams": ("target",)}
    return {}


def model_inputs(model_cfg: ModelConfig) -> tuple[str, ...]:
    """What a model of ``model_cfg`` is given, in words (recorded in every run's config and summary)."""
    method = model_cfg.method
    if method == "crt":
        return tuple(f"{s} region" for s in model_cfg.streams)
    if method == "ort":
        return ("context regions (one shared embedding, no roles)",)
    if method == "sat":
        return ("whole-image grid",)
    if method == "aben":
        extras = ("target box coordinates", "target box coverage map") if model_cfg.aben.box_inputs else ()
        return ("target crop", "whole-image grid", *extras)
    raise ValueError(f"model.method: unknown method {method!r}")


# Settings that cannot change what a run computes (or are recorded elsewhere): resuming ignores them.
NOT_IN_FINGERPRINT = (("seeds",), ("train", "device"), ("train", "checkpoint_every_steps"),
                      ("train", "checkpoint_every_minutes"), ("features", "cache_dir"), ("features", "batch_size"),
                      ("train", "parallel_runs"))


def run_fingerprint(run_config: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON-normal run config minus :data:`NOT_IN_FINGERPRINT`, its model config in the nested form (a run
    saved before ModelConfig's groups has the same fingerprint as the same run now): what a resumed run must
    match. Applied to a fingerprint it gives the fingerprint back."""
    out = json_normal(run_config)
    profile = out.get("profile")
    if isinstance(profile, dict) and isinstance(profile.get("model"), dict):
        profile["model"] = json_normal(nested_model_dict(profile["model"]))
    for path in NOT_IN_FINGERPRINT:
        node = out.get("profile", {})
        for key in path[:-1]:
            node = node.get(key, {})
        node.pop(path[-1], None)
    train = out.get("profile", {}).get("train", {})
    for name in ("max_steps", "weight_ema"):      # unset: the same run as one saved before the field existed
        if isinstance(train, dict) and train.get(name, 0) is None:
            train.pop(name)
    for name in ("method_patience", "method_min_evals"):      # the same when empty
        if isinstance(train, dict) and train.get(name) == {}:
            train.pop(name)
    return out


def data_fingerprint(samples: Sequence[Sample], vocab: Vocabulary) -> str:
    h = hashlib.sha256()
    for s in samples:
        h.update(f"{s.image_file}#{s.object_index}#{s.instruction_index};".encode())
    h.update(json.dumps(vocab.itos).encode())
    return h.hexdigest()[:16]


def check_same_run(path: Path, ckpt: Mapping[str, Any], fingerprint: Mapping[str, Any]) -> None:
    """CheckpointError naming the differing fields when the checkpoint's saved fingerprint (read in the current
    form, :func:`run_fingerprint`) is not ``fingerprint``."""
    saved = ckpt.get("run_config")
    if saved == fingerprint:
        return
    if not isinstance(saved, dict):
        raise CheckpointError(f"{path}: field 'run_config' is missing or malformed")
    try:
        saved = run_fingerprint(saved)
    except ValueError as err:
        raise CheckpointError(f"{path}: field 'run_config': {err}") from None
    if saved == fingerprint:
        return
    diffs = differing_fields(saved, fingerprint)
    shown = "; ".join(f"{name}: checkpoint has {a!r}, this run has {b!r}" for name, a, b in diffs[:6])
    more = f" (and {len(diffs) - 6} more)" if len(diffs) > 6 else ""
    raise CheckpointError(f"{path}: made by a different configuration: {shown}{more}; use another run directory "
                          f"(--run-dir) or --restart to start afresh")


_MISSING = "<not set>"


def differing_fields(saved: Any, now: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """Every leaf field where two JSON-like configs differ, as (dotted name, saved value, current value)."""
    if isinstance(saved, Mapping) and isinstance(now, Mapping):
        out = []
        for key in sorted(set(saved) | set(now), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            out += differing_fields(saved.get(key, _MISSING), now.get(key, _MISSING), name)
        return out
    return [] if saved == now else [(prefix or "run_config", saved, now)]


def _json_keys(path: Path) -> set[str]:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return set()
    return set(obj) if isinstance(obj, dict) else set()


def is_older_run_folder(folder: Path) -> bool:
    """A run folder made before folder markers (:mod:`crt_core.folders`): a checkpoint, its run lock, a ``config.json`` that
    is a run's fingerprint (it carries ``data_fingerprint`` and ``method``) or the grid's ``run.json``. A folder
    that merely has files of those names (a user's ``config.json``) is not one."""
    return ((folder / "last.pt").is_file() or (folder / "best.pt").is_file() or (folder / LOCK_NAME).is_file()
            or {"data_fingerprint", "method"} <= _json_keys(folder / "config.json")
            or {"method", "seed", "streams"} <= _json_keys(folder / "run.json"))

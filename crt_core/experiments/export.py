"""A trained run as a self-contained model folder (``crt export-model RUN --out models/default/``).

    models/default/
      model.pt        the checkpoint: config, run config, weights, step, selection score (plain types only, so
                      it loads with ``torch.load(weights_only=True)``; :mod:`crt_core.training.checkpoint`)
      config.json     the run profile and the run config (how it was made), readable without torch
      vocab.json      the vocabulary the model was trained with (:class:`crt_core.data.vocab.Vocabulary`)
      export.json     what was exported from where, with the sha256 of every file
      MODEL_CARD.md   data, training, metrics (from the run's ``metrics.json``), limits, licence

``crt generate --checkpoint models/default/model.pt`` works without the dataset: :func:`shipped_vocabulary`
finds ``vocab.json`` beside the checkpoint and checks it against the checkpoint (size, and the sha256 of its
tokens recorded in ``export.json``), where a run's ``best.pt`` needs the training data to rebuild its vocabulary.

Nothing here trains or scores: the model card's numbers are those the run wrote (``metrics.json`` of
:func:`crt_core.experiments.grid.run_one`, else ``metrics_test.json`` of ``crt evaluate``), quoted with their file.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import torch

from crt_core.experiments.generate import GenerateError, vocabulary_for
from crt_core.experiments.grid import RunSpec
from crt_core.experiments.model_folder import (CARD_FILE, CONFIG_FILE, EXPORT_FORMAT, MANIFEST_FILE, MODEL_FILE,
                                               VOCAB_FILE, ExportError, vocab_sha256)
from crt_core.experiments.variants import VARIANTS, default_variants, variant_of
from crt_core.folders import claim_folder
from crt_core.paths import atomic_write_text, display_path, read_json, resolve, sha256_file
from crt_core.training import load_run_model, object_queries, prepare_run_data
from crt_core.training.checkpoint import save_checkpoint
from crt_core.training.validation import generate_sentences

CARD_METRICS = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE", "dest_accuracy", "target_both_accuracy")
CARD_DISAMBIGUATION = (("unique_id_share", "unique id. of look-alikes"),
                       ("unique_id_reference_share", "the test references' unique id."),
                       ("spatial_share_lookalike", "spatial (look-alikes)"), ("spatial_share_other", "spatial (others)"),
                       ("spatial_true_share", "spatial true"))


def _run_metrics(run_dir: Path) -> tuple[dict[str, Any] | None, str | None]:
    for name in ("metrics.json", "metrics_test.json"):
        path = run_dir / name
        if path.is_file():
            data = read_json(path)
            return (data.get("metrics", data) if name == "metrics_test.json" else data), name
    return None, None


WEIGHT_DTYPES = {"float16": torch.float16, "float32": torch.float32}


def cast_weights(state: dict[str, Any], dtype: str) -> dict[str, Any]:
    """The state dict with every floating tensor stored as ``dtype`` (integer buffers untouched). Loading casts
    back: ``load_state_dict`` copies into the model's float32 parameters."""
    if dtype not in WEIGHT_DTYPES:
        raise ExportError(f"weights dtype {dtype!r}: choose one of {sorted(WEIGHT_DTYPES)}")
    return {k: v.to(WEIGHT_DTYPES[dtype]) if torch.is_tensor(v) and v.is_floating_point() else v
            for k, v in state.items()}


def storage_parity(ckpt_path: Path, stored_path: Path, profile: Any, data_dir: Path,
                   max_queries: int = 2000) -> dict[str, Any]:
    """Measured, not assumed: beam-search outputs of the run's float32 checkpoint and of the stored (possibly
    float16) weights on the test split (at most ``max_queries`` objects), with the share that is identical.
    ``{"status": "not measured: ..."}`` when the run's data or features cannot be loaded."""

    try:
        data = prepare_run_data(dataclasses.replace(profile, data=dataclasses.replace(
            profile.data, data_root=str(data_dir))), progress=False)
    except Exception as err:                     # no dataset here: say so, never guess
        return {"status": f"not measured: the run's data could not be loaded ({type(err).__name__}: {err})"}
    queries = object_queries(data.test)[:max_queries]
    outs = []
    for path in (ckpt_path, stored_path):
        model, _, _ = load_run_model(path)
        outs.append(generate_sentences(model, data.store, data.vocab, queries, profile.decode,
                                       torch.device("cpu"), beam=True))
    same = sum(outs[0][k] == outs[1][k] for k in outs[0])
    return {"status": "ok", "split": "test", "queries": len(outs[0]), "identical": same,
            "identical_share": round(100.0 * same / max(len(outs[0]), 1), 2),
            "decode": f"beam {profile.decode.beam_size}, max_len {profile.decode.max_len}"}


def export_model(run_dir: str | Path, out_dir: str | Path, checkpoint: str = "best.pt",
                 data_dir: str | Path | None = None, weights_dtype: str = "float16",
                 overwrite: bool = False) -> dict[str, Any]:
    """Write ``run_dir/checkpoint`` as a model folder ``out_dir`` (see the module docstring); returns the
    manifest. The vocabulary is rebuilt from the run's data (or ``data_dir``) and checked against the checkpoint
    exactly as ``crt generate`` does, so a folder is only written for a model whose vocabulary is right.

    ``weights_dtype`` "float16" (the default) stores the weights at half the size (the default CRT: 3.2 MB
    instead of 6.4 MB, so the shipped model fits in git); they are cast back to float32 on loading, and
    ``export.json``'s ``storage_parity`` records how many test-split beam outputs stay identical to the float32
    checkpoint's (:func:`storage_parity`).

    ``out_dir`` must be new, empty or a model folder of ours (:mod:`crt_core.folders`), and never the run folder
    or inside it; one that already holds an exported model is replaced only with ``overwrite``."""

    if weights_dtype not in WEIGHT_DTYPES:
        raise ExportError(f"weights dtype {weights_dtype!r}: choose one of {sorted(WEIGHT_DTYPES)}")
    run_dir, out = Path(run_dir), Path(out_dir)
    ckpt_path = run_dir / checkpoint
    if not ckpt_path.is_file():
        raise ExportError(f"{ckpt_path}: checkpoint not found (train the run first: `crt train`, or `make paper`)")
    check_model_folder(out, run_dir, overwrite)
    _model, profile, ckpt = load_run_model(ckpt_path)          # the weights fit the config
    root = resolve(data_dir) if data_dir is not None else resolve(profile.data.data_root)
    try:
        vocab = vocabulary_for(profile, ckpt, ckpt_path, Path(root))
    except GenerateError as err:
        raise ExportError(str(err)) from None
    keep = ("config", "run_config", "model", "step", "selection_metric", "value", "scores")
    stored = {k: ckpt[k] for k in keep if k in ckpt}
    stored["model"] = cast_weights(stored["model"], weights_dtype)
    stored["weights_dtype"] = weights_dtype
    save_checkpoint(out / MODEL_FILE, stored, digest=False)   # export.json records its sha256
    vocab.save(out / VOCAB_FILE)
    atomic_write_text(out / CONFIG_FILE, json.dumps({"profile": ckpt["config"], "run_config": ckpt.get("run_config")},
                                                    indent=1, sort_keys=True, default=str))
    metrics, metrics_file = _run_metrics(run_dir)
    summary = read_json(run_dir / "summary.json") if (run_dir / "summary.json").is_file() else {}
    run_config = read_json(run_dir / "config.json") if (run_dir / "config.json").is_file() else {}
    manifest = {"format": EXPORT_FORMAT, "source_run": display_path(run_dir), "source_checkpoint": checkpoint,
                "method": profile.model.method, "streams": list(profile.model.streams), "step": ckpt.get("step"),
                "vocab_size": len(vocab), "vocab_sha256": vocab_sha256(vocab),
                "metrics_file": metrics_file, "weights_dtype": weights_dtype,
                "storage_parity": storage_parity(ckpt_path, out / MODEL_FILE, profile, Path(root)),
                "files": {}}
    run_record = read_json(run_dir / "run.json") if (run_dir / "run.json").is_file() else {}
    default_variant = variant_of(profile) if profile.model.method == "crt" else None   # a `crt train` run
    manifest["variant"] = run_record.get("variant", default_variant)
    atomic_write_text(out / CARD_FILE, model_card(profile, ckpt, manifest, metrics, summary, run_config))
    for name in (MODEL_FILE, VOCAB_FILE, CONFIG_FILE, CARD_FILE):
        manifest["files"][name] = {"sha256": sha256_file(out / name), "bytes": (out / name).stat().st_size}
    atomic_write_text(out / MANIFEST_FILE, json.dumps(manifest, indent=1, sort_keys=True))
    return manifest


def _older_model_folder(folder: Path) -> bool:
    """A model folder exported before folder markers: its ``export.json`` of this format."""
    try:
        return (folder / MANIFEST_FILE).is_file() and read_json(folder / MANIFEST_FILE).get("format") == EXPORT_FORMAT
    except (ValueError, AttributeError):
        return False


def check_model_folder(out: Path, run_dir: Path, overwrite: bool) -> None:
    """Claim ``out`` for a model (:func:`crt_core.folders.claim_folder`: new, empty or a model folder of ours,
    not the run folder nor inside it), before any work; one that holds an exported model only with
    ``overwrite``."""
    claim_folder(out, "model", "--out", inputs=[("RUN", run_dir)], legacy=_older_model_folder)
    if (out / MODEL_FILE).exists() and not overwrite:
        raise ExportError(f"--out {out}: already holds an exported model ({MODEL_FILE}); pass --overwrite to "
                          f"replace it, or choose a new folder for --out")


def _fmt(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.1f}"
    return str(value)


def _parity_text(parity: dict[str, Any]) -> str:
    if parity.get("status") != "ok":
        return f"equality with the float32 checkpoint {parity.get('status', 'not measured')}."
    return (f"measured at export: {parity['identical']} of {parity['queries']} {parity['split']}-split beam outputs "
            f"({parity['identical_share']:.1f}%, {parity['decode']}) are identical to the float32 checkpoint's.")


def model_card(profile: Any, ckpt: dict[str, Any], manifest: dict[str, Any], metrics: dict[str, Any] | None,
               summary: dict[str, Any], run_config: dict[str, Any]) -> str:
    """MODEL_CARD.md: data, training, metrics, limits, licence, from the run's own files."""
    m, t, d, f = profile.model, profile.train, profile.data, profile.features
    prov = (run_config.get("data_provenance") or {})
    counts = prov.get("manifest_counts") or {}
    feats = prov.get("features") or {}
    weights = ("RANDOM weights (seed 0): features carry no ImageNet knowledge" if feats.get("random")
               else f"{feats.get('weights_source', 'default weights')}, sha256 {str(feats.get('weights_sha256'))[:16]}…")
    data_kind = ("the synthetic PFN-PIC of this repository (crt_core/data/synth.py): generated scenes, not photos"
                 if d.source == "synthetic" else "PFN-PIC (Preferred Networks, CC BY 4.0)")
    lines = [f"# Model card: {m.method.upper()} ({', '.join(m.streams) or 'grid'}) from `{manifest['source_run']}`",
             "", "Generated by `crt export-model` (crt_core/experiments/export.py) from the run's own files; "
             "do not edit.", "",
             "## Model",
             f"- Method {m.method.upper()}, streams {list(m.streams)}; d_model {m.d_model}, {m.n_heads} heads, "
             f"{m.n_enc_layers}+{m.n_dec_layers} layers, vocabulary {manifest['vocab_size']} tokens, "
             f"{_fmt(summary.get('parameters'))} parameters.",
             f"- Features: {f.backbone} ({m.feat_dim}-d), {weights}; crops {f.crop_size} px, margin {f.crop_margin}.",
             f"- Context: `{d.context}` (max {d.max_context} regions).",
             f"- Weights stored as {manifest.get('weights_dtype', 'float32')} and cast to float32 on loading; "
             + _parity_text(manifest.get("storage_parity") or {}), "",
             "## Data",
             f"- {data_kind}; data_root `{d.data_root}`; split counts {json.dumps(counts, sort_keys=True) if counts else 'n/a'}.",
             "", "## Training",
             f"- Profile `{profile.name}`: Adam {tuple(t.betas)}, lr {t.lr}, batch {t.batch_size}, schedule "
             f"{(ckpt.get('run_config') or {}).get('schedule', {}).get('schedule', t.schedule)}, seed "
             f"{(ckpt.get('run_config') or {}).get('seed', t.seed)}.",
             f"- {_fmt(summary.get('steps'))} steps ({_fmt(summary.get('samples_seen'))} samples), stopped by "
             f"{summary.get('stop_reason', 'n/a')}; best checkpoint at step {ckpt.get('step')} by "
             f"{ckpt.get('selection_metric')} = {_fmt(ckpt.get('value'))} on the valid split; device "
             f"{summary.get('device', 'n/a')}, bf16 {summary.get('bf16', 'n/a')}.", "",
             "## Metrics (test split)"]
    if metrics is None:
        lines.append("- none: the run has no metrics.json / metrics_test.json (evaluate it with `crt evaluate`).")
    else:
        lines += [f"From `{manifest['metrics_file']}` of the run (×100; beam {((metrics.get('decode') or {}).get('beam_size', 'n/a'))}).", "",
                  "| " + " | ".join(CARD_METRICS) + " |", "|" + "---|" * len(CARD_METRICS),
                  "| " + " | ".join(_fmt(metrics.get(k)) for k in CARD_METRICS) + " |"]
        if metrics.get("spice_status") and metrics.get("SPICE") is None:
            lines.append(f"\nSPICE n/a: {str(metrics['spice_status']).split(';')[0]}")
        lines += ["", "Look-alike targets (a target that shares its category and colours with another object of its "
                  "scene; crt_core.evaluation.identification):", "",
                  "| " + " | ".join(name for _, name in CARD_DISAMBIGUATION) + " |",
                  "|" + "---|" * len(CARD_DISAMBIGUATION),
                  "| " + " | ".join(_fmt(metrics.get(k)) for k, _ in CARD_DISAMBIGUATION) + " |"]
    if manifest.get("variant"):
        lines += ["", *variant_card_lines(manifest["variant"], profile, manifest["source_run"])]
    lines += ["", "## Limits",
              "- Trained on " + ("synthetic scenes: expect poor instructions on real photos; it knows only the "
                                 "generator's object categories, colours and phrasing." if d.source == "synthetic"
                                 else "PFN-PIC's tabletop scenes; other scenes are out of distribution."),
              "- English only; one target box and one of four bins (tl, tr, bl, br) per query; the target is named "
              "from its crop and context boxes, and look-alikes may still be confused (the paper's main error "
              "class).",
              "- Not a safety component: check an instruction before a robot acts on it.", "",
              "## Licence",
              "- Code and these weights: MIT (the repository's LICENSE)."
              + (" Training data generated by this repository (MIT)." if d.source == "synthetic"
                 else " Trained on PFN-PIC, CC BY 4.0 (Preferred Networks): attribute it when you share outputs."),
              ""]
    return "\n".join(lines)


def variant_card_lines(variant: str, profile: Any, source_run: str) -> list[str]:
    """The model card's section on a named variant: what it adds to the paper's CRT and how to get the faithful
    one instead (:mod:`crt_core.experiments.variants`)."""
    v = VARIANTS[variant]
    faithful = RunSpec("crt", "g", 0).run_id(profile.name)
    return ["## What it adds to the paper's CRT",
            f"- Variant `{v.name}` (ours, not the paper's): {v.description}; model options "
            f"{json.dumps(dict(v.model_fields), sort_keys=True)} (docs/design.md, the named CRT variants).",
            f"- Decoding: beam {profile.decode.beam_size}; the beam whose own text agrees with the model's spatial "
            f"plan, and the samples none of whose beams agrees searched again with {profile.decode.plan_widen_to} "
            "beams (crt_core.decoding.plan.plan_consistent_beam_search).",
            f"- The paper's faithful CRT (g) stays one command away: `crt train --profile {profile.name} --condition g "
            f"--seed 0` (or `make paper`), then `crt export-model results/runs/{faithful} --out models/faithful`; "
            f"this model came from `{source_run}`."]


DEFAULT_MODEL_DIR = "models/{profile}"
SHIPPED_VARIANT = "best"        # the shipped model: the variant that adds every disambiguation option, seed 0


def shipped_run(profile: str, results_dir: str | Path = "results/runs") -> Path:
    """The run ``make paper`` ships: variant best's seed-0 run when the profile's main job trains it
    (:func:`~crt_core.experiments.variants.default_variants`), else the faithful CRT (g) seed 0."""
    spec = (RunSpec("crt", "g", 0, SHIPPED_VARIANT) if SHIPPED_VARIANT in default_variants(profile)
            else RunSpec("crt", "g", 0))
    return resolve(results_dir) / spec.run_id(profile)


def export_default_model(profile: str = "default", results_dir: str = "results/runs",
                         out_dir: str | None = None) -> dict[str, Any] | None:
    """What ``make paper`` ends with: the profile's :func:`shipped_run` exported to ``models/<profile>/``;
    None (with a line saying why) when that run has no checkpoint."""
    run = shipped_run(profile, results_dir)
    if not (run / "best.pt").is_file():
        print(f"export-model: {run}/best.pt not found; no model exported")
        return None
    out = resolve(out_dir or DEFAULT_MODEL_DIR.format(profile=profile))
    manifest = export_model(run, out, overwrite=True)     # the job replaces the model it shipped before
    print(f"export-model: {run.name} -> {out} ({manifest['files'][MODEL_FILE]['bytes'] / 1e6:.1f} MB)")
    return manifest

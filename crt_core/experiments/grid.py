"""The experiment grid: method × ablation condition × seed, and the results store.

Every run writes ``results/runs/<run-id>/`` with ``config.json``, ``metrics.json``, ``predictions.jsonl`` and
its curves. A run whose ``metrics.json`` exists is finished and skipped, so an interrupted grid resumes where it
stopped; ``--shard i/n`` takes every n-th run so several machines can share a grid. With ``progress``, a line on
stderr after each run says k of n, the time elapsed and about how long is left
(:class:`crt_core.experiments.progress.LoopProgress`, weighted by each run's expected cost).

A run folder holds:

- ``run.json``: ``{"profile", "method", "condition", "seed", "streams"}``;
- ``config.json``, ``summary.json``, ``curves/loss.jsonl``, ``curves/valid.jsonl``, ``best.pt``/``last.pt``
  (from :func:`crt_core.training.train_run`; checkpoints are not committed);
- ``predictions.jsonl``: one line per test (image, object): ``{"key", "dest_box", "prediction", "references"}``;
- ``stage_timing.json``: where the run's wall seconds went, per stage (:mod:`crt_core.stage_timing`:
  ``{"seconds", "stages", "calls", "not_in_any_stage", "run_id", "finished_unix"}``), written just before
  ``metrics.json``; the main job's profile adds them up (:mod:`crt_core.jobs.job_profile`);
- ``metrics.json``: the paper's metrics in the object unit (×100; SPICE ``null`` when unavailable, with
  ``spice_status``; ``"unit": "object"``, ``samples``), the same metrics in the instruction unit under
  ``instruction_unit`` (``{"BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE", "samples", "spice_status"}``, see
  :mod:`crt_core.evaluation.units`),
  ``dest_accuracy``/``dest_coverage`` (×100), the synthetic target checks ``target_category_accuracy``,
  ``target_colour_accuracy``, ``target_both_accuracy`` (×100; ``null`` without metadata), ``selection_metric``,
  ``best_step``, ``best_epoch``, ``stop_reason``, ``validations``, the output diagnostics of
  :func:`crt_core.evaluation.diagnostics.output_diagnostics` (distinct sentences per object and per image, mean
  length, spatial-expression share, repeated-colour share, ``input_independent``), the per-kind spatial shares of
  :func:`crt_core.evaluation.expression_kinds.expression_kind_scores` (outputs and references), timings, decode
  settings.
  It is written last; with ``best.pt`` beside it, the run counts as finished (:func:`is_finished`), and is
  reused only when its ``config.json`` matches the grid's profile (:func:`check_finished_run`; else refused).

Aggregation reports mean ± std over seeds with **ddof = 1** (the sample standard deviation, as is usual for
"mean ± std of 5 runs"), plus a percentile bootstrap confidence interval of the mean.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from crt_core.config import ABLATIONS, METHODS, Profile, apply_overrides, get_profile, sees_target
from crt_core.errors import UserError
from crt_core.data.records import Scene, ref_key
from crt_core.data.splits import samples_of
from crt_core.evaluation.destination import destination_accuracy
from crt_core.evaluation.diagnostics import collapse_warning, output_diagnostics
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.evaluation.expression_kinds import expression_kind_scores
from crt_core.evaluation.fluency import reference_fluency_scores
from crt_core.evaluation.identification import identification_scores
from crt_core.evaluation.java import require_java
from crt_core.evaluation.lifetime import sigterm_raises
from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.predictions import destination_gold, write_predictions
from crt_core.evaluation.target_check import target_check_scores
from crt_core.evaluation.units import score_in_unit
from crt_core.experiments.parallel_runs import expected_cost, run_parallel
from crt_core.experiments.progress import LoopProgress
from crt_core.experiments.results import load_results
from crt_core.experiments.run_diagnostics import run_diagnostics
from crt_core.experiments.variants import (check_variant, main_job_conditions, main_job_seeds, variant_method,
                                             variant_profile)
from crt_core.folders import claim_folder
from crt_core.paths import atomic_write_text, read_json, resolve
from crt_core import stage_timing
from crt_core.training import (TrainOptions, data_fingerprint, evaluate_run, load_run_model, max_train_samples,
                               prepare_run_data, subset_samples, train_run)
from crt_core.training.feeder import run_splits
from crt_core.training.plateau import stopping_rule
from crt_core.training.run_config import is_older_run_folder, method_recipe, run_fingerprint


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid for one seed. ``condition`` is an ablation letter (a-g); the baselines use "g"
    for "all streams they can see"."""

    method: str
    condition: str
    seed: int
    variant: str = ""       # a named CRT variant (crt_core.experiments.variants), "" for the paper's model

    def __post_init__(self) -> None:
        if self.variant:
            check_variant(self.variant)
            variant_method(self.method, self.variant)

    @property
    def streams(self) -> tuple[str, ...]:
        return ABLATIONS[self.condition]

    def run_id(self, profile: str) -> str:
        return f"{profile}_{variant_method(self.method, self.variant)}_{self.condition}_s{self.seed}"


def run_streams(spec: RunSpec) -> tuple[str, ...]:
    """The region streams a run really sees: the condition's for CRT; ORT the context, SAT none (the grid),
    ABEN the target (with the grid); as :func:`crt_core.training.run_config.run_model_config` sets them."""
    return {"crt": spec.streams, "ort": ("context",), "sat": (), "aben": ("target",)}[spec.method]


def grid(profile: Profile, methods: tuple[str, ...] = METHODS, conditions: tuple[str, ...] = tuple(ABLATIONS),
         seeds: tuple[int, ...] | None = None, variants: tuple[str, ...] = ()) -> list[RunSpec]:
    """The paper's grid: every method with all its inputs (Table II) and CRT under each condition (Table III).
    CRT's condition (g) is shared by both tables and run once. ``variants``: named CRT variants (ours), condition
    (g), every seed, after the paper's runs."""
    seeds = tuple(profile.seeds if seeds is None else seeds)
    specs = [RunSpec(m, "g", s) for m in methods for s in seeds]
    if "crt" in methods:
        specs += [RunSpec("crt", c, s) for c in conditions if c != "g" for s in seeds]
    specs += [RunSpec("crt", "g", s, v) for v in variants for s in seeds]
    return specs


def main_job_variant_specs(profile: Profile, variants: tuple[str, ...]) -> list[RunSpec]:
    """The main job's runs of the named CRT ``variants``: each under its conditions
    (:func:`~crt_core.experiments.variants.main_job_conditions`: (g), and (f) too for variant best outside smoke)
    on its seeds (:func:`~crt_core.experiments.variants.main_job_seeds`: a diagnostic variant of the default
    profile on its first), every condition of a variant on the same seeds."""
    return [RunSpec("crt", c, s, v) for v in variants for c in main_job_conditions(profile.name, v)
            for s in main_job_seeds(profile.name, v, tuple(profile.seeds))]


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` (1-based) → (i, n)."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise UserError(f"--shard {text!r}: expected i/n, e.g. 1/4") from None
    if not 1 <= i <= n:
        raise UserError(f"--shard {text!r}: need 1 <= i <= n")
    return i, n


def take_shard(specs: list[RunSpec], i: int, n: int) -> list[RunSpec]:
    return [s for k, s in enumerate(specs) if k % n == i - 1]


def is_finished(run_dir: Path) -> bool:
    """A run is finished when its metrics *and* its best checkpoint are on disk. A fresh clone holds the
    committed metrics but no checkpoints (they are not committed), so ``make paper`` there retrains the run and
    rewrites its results, and notebooks that need the model always find one."""
    return (run_dir / "metrics.json").is_file() and (run_dir / "best.pt").is_file()


FINGERPRINT_SKIP = ("vocab_size", "feat_dim", "method", "streams")   # set from the data or the spec, compared apart


def _fields_both_have(section: str, want: dict[str, Any], have: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(key, wanted value, stored value) for every field of a config section that the stored one holds too, the
    model's groups (``crt``, ``lstm``, ...) field by field (``crt.relations``): a field the stored config predates
    is skipped, not a difference. Other dict values (``train.epochs``) compare whole."""
    out = []
    for key, value in want.items():
        if key not in have:
            continue
        if section == "model" and isinstance(value, dict) and isinstance(have[key], dict):
            out += [(f"{key}.{name}", v, have[key][name]) for name, v in value.items() if name in have[key]]
        else:
            out.append((key, value, have[key]))
    return out


def finished_config_mismatch(run_dir: Path, profile: Profile, spec: RunSpec, data: Any = None) -> list[str]:
    """How the stored ``config.json`` of a finished run differs from what ``profile`` and ``spec`` would train
    (empty: the same run). Settings that cannot change a result (:data:`NOT_IN_FINGERPRINT`) are ignored, and so
    are fields the stored config predates. With ``data`` (the grid's RunData), the run's training samples and
    vocabulary are compared too (regenerated data makes an old run stale)."""
    config_file = run_dir / "config.json"
    if not config_file.is_file():
        return ["config.json missing (cannot tell how the run was made)"]
    try:
        stored = read_json(config_file)
    except (ValueError, UnicodeDecodeError) as err:
        return [f"config.json unreadable ({err})"]

    streams = spec.streams if spec.method == "crt" else None     # the run's own recipe, as the loop sets it
    schedule = dict(profile.train.method_schedule or {}).get(spec.method, profile.train.schedule)
    run_profile = dataclasses.replace(
        profile, model=dataclasses.replace(profile.model, **method_recipe(profile, spec.method, streams)),
        train=stopping_rule(dataclasses.replace(profile.train, schedule=schedule),
                            sees_target(spec.method, run_streams(spec)), spec.method))
    expected = run_fingerprint({"profile": run_profile.to_dict()})["profile"]
    try:        # the model config in the nested form, whether the run saved it flat (before the groups) or not
        stored_profile = run_fingerprint({"profile": stored.get("profile") or {}})["profile"]
    except ValueError as err:
        return [f"config.json: {err}"]
    run_length_warmup = schedule == "noam" and profile.train.warmup_fraction is not None
    diffs = []
    for section, values in expected.items():
        if not isinstance(values, dict):
            continue
        have = stored_profile.get(section) or {}
        for key, want, had in _fields_both_have(section, values, have):
            if key in FINGERPRINT_SKIP:
                continue
            if section == "train" and key == "warmup" and run_length_warmup:
                continue        # a share of the run's length: the data fingerprint and the epochs compare it
            if had != want:
                diffs.append(f"{section}.{key}: run has {had!r}, profile {profile.name!r} has {want!r}")
    want_streams = list(spec.streams) if spec.method == "crt" else None
    for key, want in (("method", spec.method), ("seed", spec.seed), ("streams", want_streams)):
        if want is not None and key in stored and stored[key] != want:
            diffs.append(f"{key}: run has {stored[key]!r}, grid wants {want!r}")
    if data is not None and "data_fingerprint" in stored:
        samples = subset_samples(samples_of(data.train), max_train_samples(profile.train, spec.method), spec.seed)
        want = data_fingerprint(samples, data.vocab)
        if stored["data_fingerprint"] != want:
            diffs.append(f"data_fingerprint: the run was trained on other data or another vocabulary "
                         f"({stored['data_fingerprint']} vs {want}; was the dataset regenerated?)")
    return diffs


def check_finished_run(run_dir: Path, profile: Profile, spec: RunSpec, data: Any = None) -> None:
    """Refuse (UserError, exit 2) a finished run made with other settings (or other data) instead of reporting
    it as this profile's result."""
    diffs = finished_config_mismatch(run_dir, variant_profile(profile, spec.variant), spec, data)
    if diffs:
        raise UserError(f"{run_dir}: finished, but with other settings than this grid's: {'; '.join(diffs)}. "
                         f"It is not reused; delete the folder to rerun it, or give another --results folder")


# ---------------------------------------------------------------------------------------------------------------
# running the grid


def reference_destination_accuracy(scenes: list[Scene]) -> dict[str, Any]:
    """The destination parser's accuracy on the human (or synthetic) reference sentences: a check of the parser
    itself (references that leave the destination out cannot be parsed, so a model can score above it)."""
    sentences, gold = {}, {}
    for s in scenes:
        for i, o in enumerate(s.objects):
            for j, text in enumerate(o.instructions):
                sentences[f"{ref_key(s.image_file, i)}/{j}"] = text
                gold[f"{ref_key(s.image_file, i)}/{j}"] = o.dest_box
    return destination_accuracy(sentences, gold)


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True, default=str))


def output_scores(predictions: dict[str, str], scenes: list[Scene], scorer) -> dict[str, Any]:
    """What a run's ``metrics.json`` and a reranked run's ``rerank/metrics.json`` carry beside the object-unit
    metrics: instruction unit, target checks, unique identification and the disambiguation diagnostics (with the
    per-kind shares of :mod:`crt_core.evaluation.expression_kinds`), the references' repeated-colour share
    (:mod:`crt_core.evaluation.fluency`), destination parser, diagnostics."""

    refs = {ref_key(s.image_file, i): o.instructions for s in scenes for i, o in enumerate(s.objects)}
    dest = destination_accuracy(predictions, destination_gold(scenes))
    return {"instruction_unit": score_in_unit(predictions, refs, "instruction", scorer.score),
            **target_check_scores(predictions, scenes), **identification_scores(predictions, scenes),
            **disambiguation_scores(predictions, scenes), **expression_kind_scores(predictions, scenes),
            **reference_fluency_scores(predictions, scenes),
            "dest_accuracy": 100.0 * dest["accuracy"], "dest_coverage": 100.0 * dest["coverage"],
            **output_diagnostics(predictions)}


def run_one(profile: Profile, spec: RunSpec, results_dir: str | Path, data, scorer, progress: bool = True
            ) -> dict[str, Any]:
    """Train, then evaluate on the test split, one run; a finished run is read back instead."""
    run_dir = Path(results_dir) / spec.run_id(profile.name)
    if is_finished(run_dir):
        check_finished_run(run_dir, profile, spec, data)
        return read_json((run_dir / "metrics.json"))
    claim_folder(run_dir, "run", "--results", legacy=is_older_run_folder)    # ours or new, before run.json
    _write_json(run_dir / "run.json", {"profile": profile.name, **asdict(spec), "streams": list(run_streams(spec))})
    stages_before, t0 = stage_timing.snapshot(), time.perf_counter()
    streams = spec.streams if spec.method == "crt" else None
    summary = train_run(variant_profile(profile, spec.variant), spec.method, streams, spec.seed, run_dir, data=data,
                        options=TrainOptions(progress=progress))
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    ev = evaluate_run(run_dir, "test", data=data, score_fn=scorer.score, write=False)
    write_predictions(run_dir / "predictions.jsonl", ev["predictions"], data.test)
    metrics = dict(ev["metrics"], unit="object", samples=ev["samples"])
    metrics.update(output_scores(ev["predictions"], data.test, scorer))
    if spec.method == "crt" and spec.condition == "g":   # what needs the model: samples, probes, direction pairs
        with stage_timing.stage(stage_timing.RUN_DIAGNOSTICS):                   # ~14-15 s a default-profile run
            model, _, _ = load_run_model(run_dir / "best.pt")
            metrics.update(run_diagnostics(model, data, seed=spec.seed, max_len=profile.decode.max_len))
    else:
        metrics["run_diagnostics_status"] = ("n/a: the model diagnostics run for CRT (g) and its variants (the "
                                             "main job's budget)")
    metrics.update({"spice_status": ev["spice_status"], "selection_metric": ev.get("selection_metric"),
                    "best_step": ev.get("step"), "best_epoch": summary.get("best_epoch"),
                    "stop_reason": summary.get("stop_reason"), "validations": summary.get("validations"),
                    "patience": summary.get("patience"), "min_evals": summary.get("min_evals"),
                    "inputs": summary.get("inputs"), "train_seconds": round(train_s, 2),
                    "eval_seconds": round(time.perf_counter() - t1, 2), "decode": ev["decode"],
                    "train_summary": {k: v for k, v in summary.items() if isinstance(v, (int, float, str))}})
    for key in ("same_kind_auc_valid", "plan_threshold_valid"):     # a variant's held-out checks, when it has them
        if summary.get(key) is not None:
            metrics[key] = summary[key]
    # a command (progress on) says so as the run ends; a notebook shows it once, with its diagnostics table
    warning = collapse_warning(spec.run_id(profile.name), metrics, spec.method, spec.condition)
    if warning and progress:
        print(warning, flush=True)
    _write_json(run_dir / stage_timing.RUN_STAGE_FILE,
                stage_timing.stages_since(stages_before, time.perf_counter() - t0, run_id=spec.run_id(profile.name),
                                          finished_unix=round(time.time(), 3)))
    _write_json(run_dir / "metrics.json", metrics)     # written last: its presence marks the run finished
    return metrics


def run_grid(profile: Profile, specs: list[RunSpec], results_dir: str | Path = "results/runs",
             data=None, progress: bool = True) -> pd.DataFrame:
    """Run every spec not yet finished (one METEOR start for the whole grid) and return :func:`load_results`."""

    results_dir = resolve(results_dir)
    todo = [s for s in specs if not is_finished(results_dir / s.run_id(profile.name))]
    finished = [s for s in specs if s not in todo]
    if finished:                    # refuse up front, before hours of training, a finished run of other settings
        reference = data if data is not None else run_splits(profile)[1]     # train scenes and vocabulary
        for spec in finished:
            check_finished_run(results_dir / spec.run_id(profile.name), profile, spec, reference)
    if todo:
        require_java()          # every run is scored with METEOR (Java): refuse before training, not after it
    workers = max(1, int(profile.train.parallel_runs))
    if len(todo) > 1 and workers > 1:       # side by side in worker processes (crt_core.experiments.parallel_runs)

        data_dir = None if data is None else data.provenance.get("data_dir")
        run_parallel(run_one, profile, todo, results_dir, data_dir, workers, profile.train.threads,
                     progress=progress)
    elif todo:
        data = data if data is not None else prepare_run_data(profile, progress=progress)
        previous_threads = torch.get_num_threads()
        if profile.train.threads:
            torch.set_num_threads(profile.train.threads)
        try:
            ids = [s.run_id(profile.name) for s in todo]
            eta = LoopProgress("crt grid", ids, {i: expected_cost(profile, s) for i, s in zip(ids, todo)},
                               enabled=progress)
            with sigterm_raises("crt grid: terminated (SIGTERM); finished runs are kept, the next call resumes"), \
                    Scorer() as scorer:                      # on SIGTERM the scorer's METEOR is closed first
                for k, spec in enumerate(todo, 1):
                    if progress:
                        print(f"[{k}/{len(todo)}] {spec.run_id(profile.name)}", flush=True)
                    run_one(profile, spec, results_dir, data, scorer, progress=progress)
                    eta.finished(ids[k - 1], running=ids[k:k + 1])
        finally:
            torch.set_num_threads(previous_threads)
    return load_results(results_dir, profile.name)


def ensure_runs(profile_name: str, methods: tuple[str, ...] = METHODS, conditions: tuple[str, ...] = ("g",),
                results_dir: str | Path = "results/runs", progress: bool = True, overrides: list[str] | None = None,
                variants: tuple[str, ...] = ()) -> pd.DataFrame:
    """What the notebooks call: the profile's grid restricted to ``methods`` × ``conditions`` (CRT only for
    conditions other than g) plus the main job's runs of the named CRT ``variants`` (:func:`main_job_variant_specs`,
    whatever ``conditions`` says: variant best under (g) and (f), a diagnostic variant of the default profile on
    its first seed only), trained where not finished, as a DataFrame of finished runs."""
    profile = apply_overrides(get_profile(profile_name), overrides or [])
    specs = [s for s in grid(profile, methods=methods, conditions=conditions) if s.condition in conditions]
    specs += main_job_variant_specs(profile, tuple(variants))
    df = run_grid(profile, specs, results_dir=results_dir, progress=progress)
    wanted = {s.run_id(profile.name) for s in specs}
    return df[df["run_id"].isin(wanted)].reset_index(drop=True) if len(df) else df

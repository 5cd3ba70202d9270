"""The paper profile end to end on PFN-PIC-sized synthetic data, a bounded number of steps per run, and its
**scale report** (``crt reproduce --profile paper --dry-run [--steps N] [--images N]``).

Every stage is the real code path of ``make paper`` under the ``paper`` profile (Table I: 6+6 layers, d 512,
8 heads, batch 15; ResNet-50 features), with three changes, all recorded in the report:

- the data is the synthetic PFN-PIC at PFN-PIC's size (:func:`crt_core.config.paper_scale_data`; ``images``
  may be fewer to fit a CPU budget, and the report then projects to 1,180);
- the backbone has RANDOM weights (``features.weights = "random"``, recorded in the features' provenance): no
  ResNet-50 weights can be had offline, and the time and memory do not depend on the values of the weights;
- every run stops after ``train.max_steps`` optimiser steps.

Stages: data (generate), features (extract + cache write, then a cache hit), per method one run
(:func:`crt_core.experiments.grid.run_one`: train, greedy validation, beam search over the whole test split,
scores, ``metrics.json``), the tables (:func:`crt_core.report.tables.tables.write_all_tables`) and the model export
(:func:`crt_core.experiments.export.export_model`). Per stage: wall time, the peak resident memory *during the stage*
(``/proc/self/statm`` sampled every 20 ms, beside ``resource.getrusage``'s process peak so far) and, when
``tracemalloc=True``, the Python heap peak (torch's tensors are not in it; it slows Python code down, so it is
off by default).

**Projection** of a full run per method: steps per epoch at full size (measured samples per train image ×
PFN-PIC's 1,044 train images, ABEN capped to its 4,000 samples) × the method's epoch cap × the measured seconds
per step, plus one validation per epoch (measured seconds, scaled by the valid split's size) and the test
evaluation (measured; the test split is 20 images at any size). These are upper bounds (a run may stop on
patience), and on this machine they are **CPU-measured**; ``data_scripts/gpu_check.py`` measures them on a GPU.
"""
from __future__ import annotations

import json
import math
import os
import platform
import resource
import threading
import time
import tracemalloc as _tracemalloc
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import torch

from crt_core.config import ABLATIONS, METHODS, PAPER_SCALE, Profile, apply_overrides, get_profile, paper_scale_data
from crt_core.data.prepare import ensure_dataset
from crt_core.evaluation.metrics import Scorer
from crt_core.experiments.export import export_model
from crt_core.experiments.grid import RunSpec, run_one
from crt_core.paths import atomic_write_text, display_path, resolve
from crt_core.report.tables.tables import write_all_tables
from crt_core.training import epochs_for, max_train_samples, prepare_run_data

FULL_TRAIN_IMAGES = round((PAPER_SCALE["images"] - PAPER_SCALE["test_images"]) * 0.9)   # 1,044 (valid 116)
FULL_VALID_IMAGES = PAPER_SCALE["images"] - PAPER_SCALE["test_images"] - FULL_TRAIN_IMAGES
PAPER_SEEDS = 5


def _rss_bytes() -> int:
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):       # not Linux: the process peak is all we have
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


@dataclass
class Stage:
    name: str
    seconds: float = 0.0
    peak_rss_mb: float = 0.0          # sampled during the stage
    process_peak_rss_mb: float = 0.0  # getrusage ru_maxrss after the stage (peak of the whole process so far)
    python_heap_peak_mb: float | None = None
    info: dict[str, Any] = field(default_factory=dict)


class StageMeter:
    """Times stages and samples their resident memory: ``with meter.stage("features") as info: ...``."""

    def __init__(self, tracemalloc: bool = False, interval_s: float = 0.02) -> None:
        self.stages: list[Stage] = []
        self.tracemalloc, self.interval_s = tracemalloc, interval_s

    @contextmanager
    def stage(self, name: str) -> Iterator[dict[str, Any]]:
        record = Stage(name)
        peak, stop = [_rss_bytes()], threading.Event()

        def sample() -> None:
            while not stop.wait(self.interval_s):
                peak[0] = max(peak[0], _rss_bytes())

        sampler = threading.Thread(target=sample, daemon=True)
        if self.tracemalloc:
            _tracemalloc.start()
            _tracemalloc.reset_peak()
        sampler.start()
        t0 = time.perf_counter()
        try:
            yield record.info
        finally:
            record.seconds = round(time.perf_counter() - t0, 3)
            stop.set()
            sampler.join()
            record.peak_rss_mb = round(max(peak[0], _rss_bytes()) / 2**20, 1)
            record.process_peak_rss_mb = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
            if self.tracemalloc:
                record.python_heap_peak_mb = round(_tracemalloc.get_traced_memory()[1] / 2**20, 1)
                _tracemalloc.stop()
            self.stages.append(record)
            print(f"[scale] {name}: {record.seconds:.1f} s, peak RSS {record.peak_rss_mb:.0f} MB", flush=True)


def folder_bytes(path: str | Path) -> int:
    path = Path(path)
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else 0


def dry_run_profile(images: int, steps: int, work_dir: Path, width: int = PAPER_SCALE["width"],
                    height: int = PAPER_SCALE["height"], overrides: list[str] | None = None,
                    data_root: str | None = None) -> Profile:
    """The ``paper`` profile on synthetic paper-scale data, random ResNet-50 weights, ``steps`` steps a run."""
    profile = get_profile("paper")
    profile.data = paper_scale_data(images, width, height, data_root=data_root or str(work_dir / "data"))
    profile.features.weights = "random"
    profile.features.allow_random_weights = True
    profile.features.cache_dir = str(work_dir / "cache" / "features")
    profile.train.max_steps = steps
    profile.seeds = (0,)
    return apply_overrides(profile, list(overrides or []))


def project_run(profile: Profile, method: str, metrics: dict[str, Any], samples_per_train_image: float,
                valid_images: int, valid_seconds: float | None) -> dict[str, Any]:
    """The full-size run's time from a bounded run's measurements (see the module docstring)."""
    summary = metrics.get("train_summary") or {}
    sps = summary.get("seconds_per_step_this_process")
    samples = round(samples_per_train_image * FULL_TRAIN_IMAGES)
    cap = max_train_samples(profile.train, method)
    if cap is not None:
        samples = min(samples, cap)
    steps_per_epoch = math.ceil(samples / profile.train.batch_size)
    epochs = epochs_for(profile.train, method)
    validations = epochs * max(1.0, profile.train.evals_per_epoch or 1.0)
    valid_s = (valid_seconds or 0.0) * FULL_VALID_IMAGES / max(valid_images, 1)
    train_s = steps_per_epoch * epochs * sps if sps else None
    total = None if train_s is None else train_s + validations * valid_s + float(metrics.get("eval_seconds") or 0)
    return {"method": method, "train_samples": samples, "steps_per_epoch": steps_per_epoch, "epoch_cap": epochs,
            "seconds_per_step": sps, "samples_per_second": (profile.train.batch_size / sps) if sps else None,
            "validations": validations, "seconds_per_validation": round(valid_s, 2),
            "test_eval_seconds": metrics.get("eval_seconds"),
            "projected_hours": None if total is None else round(total / 3600, 2), "measured_on": "CPU-measured"}


def grid_hours(projections: dict[str, dict[str, Any]], seeds: int = PAPER_SEEDS) -> dict[str, Any]:
    """Tables II and III: the four methods plus CRT's six other conditions (a)-(f), ``seeds`` seeds each (an
    ablation is timed as CRT (g): the same model over fewer regions, so an upper bound)."""
    crt = projections.get("crt", {}).get("projected_hours")
    per_seed = sum((p.get("projected_hours") or 0.0) for p in projections.values())
    per_seed += (len(ABLATIONS) - 1) * (crt or 0.0)
    runs = (len(projections) + len(ABLATIONS) - 1) * seeds
    return {"runs": runs, "seeds": seeds, "hours_one_worker": round(per_seed * seeds, 1),
            "measured_on": "CPU-measured"}


def _shown(path: Path, work: Path) -> str:
    """A path as the report shows it: ``<work>/...`` inside the dry run's work folder, else repo-relative
    (:func:`crt_core.paths.display_path`); never a machine's absolute path."""
    try:
        return str(Path("<work>") / Path(path).resolve().relative_to(Path(work).resolve()))
    except ValueError:
        return display_path(path)


def _data_stage(meter: StageMeter, profile: Profile, images: int, work: Path, progress: bool) -> None:
    """Stage: generate the synthetic paper-scale dataset (or find it)."""
    with meter.stage("data: synthetic paper-scale generation") as info:
        root = ensure_dataset(profile.data, progress=progress)
        info.update(images=images, width=profile.data.image_width, height=profile.data.image_height,
                    data_bytes=folder_bytes(root), data_dir=_shown(root, work))


def _feature_stages(meter: StageMeter, profile: Profile, work: Path) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """Stages: extract the features and write the cache, then load them again (a cache hit) → (the run data,
    the features' provenance, the extraction stage's info)."""
    with meter.stage("features: extract + cache write (ResNet-50, random weights)") as info:
        data = prepare_run_data(profile)
        prov = data.store.provenance
        cache_file = Path(prov["cache_file"])
        info.update(cache_hit=prov.get("cache_hit"), cache_file=_shown(cache_file, work),
                    cache_bytes=cache_file.stat().st_size, backbone=prov.get("backbone"),
                    random_weights=prov.get("random"), weights_source=prov.get("weights_source"),
                    crops=sum(f.object_feats.shape[0] + f.bin_feats.shape[0]
                              + (0 if f.context_feats is None else f.context_feats.shape[0])
                              for f in data.store.images.values()))
    feature_info = meter.stages[-1].info
    del data
    with meter.stage("features: cache hit (load)") as info:
        data = prepare_run_data(profile)
        info.update(cache_hit=data.store.provenance.get("cache_hit"))
    return data, prov, feature_info


def _split_counts(data: Any) -> dict[str, dict[str, int]]:
    """Images, objects and samples per split."""
    return {s: {"images": len(data.scenes(s)), "objects": sum(len(x.objects) for x in data.scenes(s)),
                "samples": sum(len(o.instructions) for x in data.scenes(s) for o in x.objects)}
            for s in ("train", "valid", "test")}


def _run_stages(meter: StageMeter, profile: Profile, methods: tuple[str, ...], runs_dir: Path, data: Any,
                counts: dict[str, dict[str, int]], steps: int, progress: bool) -> dict[str, dict[str, Any]]:
    """Stages: one bounded run per method (train, validation, test beam search) → each method's projection."""
    samples_per_image = counts["train"]["samples"] / max(counts["train"]["images"], 1)
    projections: dict[str, dict[str, Any]] = {}
    with Scorer() as scorer:
        for method in methods:
            spec = RunSpec(method, "g", 0)
            with meter.stage(f"run {method}: {steps} train steps + validation + test beam search") as info:
                metrics = run_one(profile, spec, runs_dir, data, scorer, progress=progress)
                run_dir = runs_dir / spec.run_id(profile.name)
                valid = [json.loads(line) for line in (run_dir / "curves" / "valid.jsonl").open()]
                info.update(train_seconds=metrics.get("train_seconds"), eval_seconds=metrics.get("eval_seconds"),
                            steps=(metrics.get("train_summary") or {}).get("steps"),
                            stop_reason=metrics.get("stop_reason"),
                            seconds_per_step=(metrics.get("train_summary") or {}).get("seconds_per_step_this_process"),
                            validation_seconds=valid[-1]["seconds"] if valid else None,
                            parameters=(metrics.get("train_summary") or {}).get("parameters"),
                            test_queries=counts["test"]["objects"], checkpoint_bytes=folder_bytes(run_dir / "best.pt"),
                            **{k: metrics.get(k) for k in ("CIDEr-D", "BLEU4")})
            projections[method] = project_run(profile, method, metrics, samples_per_image, counts["valid"]["images"],
                                              info["validation_seconds"])
    return projections


def _table_and_export_stages(meter: StageMeter, profile: Profile, methods: tuple[str, ...], runs_dir: Path,
                             work: Path) -> None:
    """Stages: the paper's tables, then (with CRT among the methods) the model export."""
    with meter.stage("tables") as info:
        written = write_all_tables(runs_dir, out_dir=work / "paper_tables", profile=profile.name)
        info.update(files=len(written))
    if "crt" in methods:
        with meter.stage("export model (CRT g seed 0)") as info:
            manifest = export_model(runs_dir / RunSpec("crt", "g", 0).run_id(profile.name), work / "model")
            info.update(model_bytes=manifest["files"]["model.pt"]["bytes"])


def _machine() -> dict[str, Any]:
    """The machine the dry run measured on."""
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "cuda": torch.cuda.is_available()}


def _full_size_estimates(meter: StageMeter, feature_info: dict[str, Any], images: int) -> dict[str, Any]:
    """Feature extraction time, cache and data size at PFN-PIC's 1,180 images (linear in the images)."""
    scale = PAPER_SCALE["images"] / images
    return {
        "images": PAPER_SCALE["images"],
        "feature_extraction_hours": round(meter.stages[1].seconds * scale / 3600, 2),
        "cache_gb": round(feature_info["cache_bytes"] * scale / 1e9, 2),
        "data_gb": round(meter.stages[0].info["data_bytes"] * scale / 1e9, 2),
        "note": "linear in the number of images (per-image work); CPU-measured",
    }


def run_dry_run(images: int = PAPER_SCALE["images"], steps: int = 20, work_dir: str | Path = "cache/scale",
                report_dir: str | Path = "results/scale", methods: tuple[str, ...] = METHODS,
                width: int = PAPER_SCALE["width"], height: int = PAPER_SCALE["height"],
                overrides: list[str] | None = None, tracemalloc: bool = False, progress: bool = True,
                data_root: str | None = None) -> dict[str, Any]:
    """Run every stage (module docstring) and write ``report_dir/scale_report.json`` and ``.md``; return the
    report."""
    work, report_dir = resolve(work_dir), resolve(report_dir)
    profile = dry_run_profile(images, steps, work, width, height, overrides, data_root)
    meter = StageMeter(tracemalloc=tracemalloc)
    runs_dir = work / "runs"
    _data_stage(meter, profile, images, work, progress)
    data, prov, feature_info = _feature_stages(meter, profile, work)
    counts = _split_counts(data)
    projections = _run_stages(meter, profile, methods, runs_dir, data, counts, steps, progress)
    _table_and_export_stages(meter, profile, methods, runs_dir, work)
    report = {
        "what": "crt reproduce --profile paper --dry-run: every stage of the paper profile on synthetic "
                "paper-scale data, a bounded number of steps per run",
        "size_used": {"images": images, "width": profile.data.image_width, "height": profile.data.image_height,
                      "steps_per_run": steps,
                      "methods": list(methods), "overrides": list(overrides or [])},
        "split_counts": counts,
        "machine": _machine(),
        "features_provenance": {k: prov.get(k) for k in ("backbone", "random", "random_seed", "weights_source",
                                                         "feat_dim", "crop_size", "grid_size")},
        "stages": [vars(s) for s in meter.stages],
        "full_size_estimates": _full_size_estimates(meter, feature_info, images),
        "projected_full_runs": projections,
        "projected_grid": grid_hours(projections),
    }
    write_report(report, report_dir)
    return report


def report_markdown(report: dict[str, Any]) -> str:
    size, est = report["size_used"], report["full_size_estimates"]
    lines = ["# Scale report: the paper profile on synthetic PFN-PIC-sized data (dry run)", "",
             f"Generated by `crt reproduce --profile paper --dry-run` (crt_core/jobs/scale.py). Size used: "
             f"{size['images']} images of {size['width']} x {size['height']} px, {size['steps_per_run']} steps per "
             f"run; machine: {report['machine']['cpus']} CPUs, torch {report['machine']['torch']} with "
             f"{report['machine']['torch_threads']} threads, CUDA {report['machine']['cuda']}. Features: ResNet-50 "
             f"with RANDOM weights (recorded in provenance: {report['features_provenance'].get('weights_source')}).",
             "", "Split counts: " + ", ".join(f"{k} {v['images']} images / {v['objects']} objects / "
                                             f"{v['samples']} samples" for k, v in report["split_counts"].items()),
             "", "## Stages (measured)", "",
             "| stage | seconds | peak RSS during stage (MB) | process peak (MB) | notes |", "|---|---|---|---|---|"]
    for s in report["stages"]:
        notes = ", ".join(f"{k} {v}" for k, v in s["info"].items()
                          if k in ("cache_bytes", "crops", "data_bytes", "steps", "seconds_per_step",
                                   "validation_seconds", "eval_seconds", "test_queries", "parameters",
                                   "model_bytes", "cache_hit"))
        lines.append(f"| {s['name']} | {s['seconds']:.1f} | {s['peak_rss_mb']:.0f} | "
                     f"{s['process_peak_rss_mb']:.0f} | {notes} |")
    lines += ["", f"## Full size ({est['images']} images; {est['note']})", "",
              f"- feature extraction: {est['feature_extraction_hours']} h; feature cache on disk: {est['cache_gb']} GB;"
              f" synthetic images on disk: {est['data_gb']} GB", "",
              "## Projected full runs (CPU-measured; upper bounds: the epoch cap, one validation per epoch)", "",
              "| method | s/step | samples/s | steps/epoch | epochs | s/validation | test eval s | hours |",
              "|---|---|---|---|---|---|---|---|"]
    for p in report["projected_full_runs"].values():
        sps = p["seconds_per_step"]
        lines.append(f"| {p['method']} | {sps if sps is None else round(sps, 3)} | "
                     f"{p['samples_per_second'] and round(p['samples_per_second'], 1)} | {p['steps_per_epoch']} | "
                     f"{p['epoch_cap']} | {p['seconds_per_validation']} | {p['test_eval_seconds']} | "
                     f"{p['projected_hours']} |")
    lines.append("\nThe first run's test evaluation includes METEOR's Java start (about 10 s), paid once per grid.")
    g = report["projected_grid"]
    lines += ["", f"Whole Table II/III grid: {g['runs']} runs ({g['seeds']} seeds): **{g['hours_one_worker']} h** "
                  f"on one such machine ({g['measured_on']}); shard it with `crt grid --shard i/n`.", ""]
    return "\n".join(lines)


def write_report(report: dict[str, Any], report_dir: str | Path) -> tuple[Path, Path]:
    report_dir = Path(report_dir)
    report_dir.mkdir(parents=True, exist_ok=True)
    js, md = report_dir / "scale_report.json", report_dir / "scale_report.md"
    atomic_write_text(js, json.dumps(report, indent=1, sort_keys=True, default=str))
    atomic_write_text(md, report_markdown(report))
    return js, md

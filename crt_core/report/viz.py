"""Figures: scenes with their boxes, sentence-length histograms. Matplotlib only; every function returns the
figure so notebooks can show it and save it under ``results/figures/``."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Iterable

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from crt_core.config import DataConfig
from crt_core.data.records import BBox, Scene
from crt_core.features.regions import crop_region, scene_context_boxes
from crt_core.paths import resolve

TARGET_COLOUR = "#4fc3f7"       # light blue, as in the paper's Fig. 5
DESTINATION_COLOUR = "#e53935"  # red
CONTEXT_COLOUR = "#ffee58"


def _box(ax, bbox: BBox, colour: str, width: float, style: str = "-", label: str | None = None) -> None:
    ax.add_patch(Rectangle((bbox.x, bbox.y), bbox.width, bbox.height, fill=False, edgecolor=colour,
                           linewidth=width, linestyle=style, label=label))


def draw_scene(scene: Scene, image: np.ndarray, target_index: int | None = None, dest_box: str | None = None,
               bins: dict[str, BBox] | None = None, show_context: bool = True, title: str | None = None,
               ax=None):
    """The image with every annotated box; the target in light blue and the destination bin in red."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 5.6))
    else:
        fig = ax.figure
    ax.imshow(image)
    if show_context:
        for i, obj in enumerate(scene.objects):
            if i != target_index:
                _box(ax, obj.bbox, CONTEXT_COLOUR, 0.8, "--")
    if target_index is not None:
        _box(ax, scene.objects[target_index].bbox, TARGET_COLOUR, 2.5, label="target")
        dest_box = dest_box or scene.objects[target_index].dest_box
    if dest_box is not None and bins is not None:
        _box(ax, bins[dest_box], DESTINATION_COLOUR, 2.5, label=f"destination ({dest_box})")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    if target_index is not None:
        ax.legend(loc="lower right", fontsize=7, framealpha=0.8)
    return fig


def length_histograms(lengths_by_split: dict[str, Iterable[int]], max_len: int | None = None):
    """Histograms of sentence length in tokens, one panel per split; a dashed line marks the vocabulary's
    max_len (longer sentences are truncated)."""
    names = list(lengths_by_split)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 2.6), sharey=False, squeeze=False)
    for ax, name in zip(axes[0], names):
        values = np.asarray(list(lengths_by_split[name]))
        ax.hist(values, bins=np.arange(values.min(initial=0), values.max(initial=1) + 2) - 0.5, color="#607d8b")
        if max_len is not None:
            ax.axvline(max_len + 0.5, color="#e53935", linestyle="--", linewidth=1)
        ax.set_title(f"{name} (n={len(values)}, mean {values.mean() if len(values) else 0:.1f})", fontsize=9)
        ax.set_xlabel("tokens")
    axes[0][0].set_ylabel("instructions")
    fig.tight_layout()
    return fig


def save_figure(fig, name: str, folder: str | Path = "results/figures") -> Path:
    out = resolve(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def example_target(scenes: list[Scene]) -> tuple[Scene, int]:
    """A scene and target worth showing: the first object with a look-alike in its scene (from the synthetic
    metadata, so its instructions need a spatial referring expression), else the first object."""
    for scene in scenes:
        for i, obj in enumerate(scene.objects):
            if obj.extra.get("synthetic", {}).get("ambiguous"):
                return scene, i
    if not scenes or not scenes[0].objects:
        raise ValueError("no annotated object to show")
    return scenes[0], 0


def sample_crops(image, scene: Scene, target_index: int, bins: dict[str, BBox], margin: float, size: int,
                 max_context: int, dest_box: str | None = None,
                 data_cfg: DataConfig | None = None) -> list[tuple[str, np.ndarray]]:
    """The crops the backbone sees for one sample, in the CRB order: target, destination, context (nearest
    first; with ``data_cfg``, its ``context`` mode, e.g. the image's simulated detections in reading order).
    ``image`` is (3, H, W) in [0, 1]; returns (label, HxWx3 array) pairs."""

    dest_box = dest_box or scene.objects[target_index].dest_box
    boxes = [o.bbox for o in scene.objects]
    cfg = DataConfig(context="annotated_nearest") if data_cfg is None else data_cfg
    cfg = dataclasses.replace(cfg, max_context=max_context)
    context = scene_context_boxes(scene.image_file, boxes, target_index, cfg, image.shape[2], image.shape[1])
    named = [("target", boxes[target_index]), (f"destination ({dest_box})", bins[dest_box])]
    named += [(f"context {k + 1}", box) for k, box in enumerate(context)]
    return [(label, crop_region(image, box, margin, size).permute(1, 2, 0).numpy()) for label, box in named]


def draw_crops(crops: list[tuple[str, np.ndarray]], columns: int = 6):
    """A grid of labelled crops."""
    rows = (len(crops) + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(1.7 * columns, 1.9 * rows), squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, (label, crop) in zip(axes.flat, crops):
        ax.imshow(np.clip(crop, 0, 1))
        ax.set_title(label, fontsize=8)
    fig.tight_layout()
    return fig


def heatmap(matrix, row_labels: list[str], col_labels: list[str], title: str, ax=None, cmap: str = "viridis"):
    """A labelled heatmap of a (rows, cols) matrix, e.g. ω_G or ω over the regions."""
    matrix = np.asarray(matrix, dtype=float)
    if ax is None:
        fig, ax = plt.subplots(figsize=(0.45 * len(col_labels) + 1.6, 0.4 * len(row_labels) + 1.0))
    else:
        fig = ax.figure
    im = ax.imshow(matrix, cmap=cmap, aspect="auto")
    ax.set_xticks(range(len(col_labels)), col_labels, rotation=60, fontsize=7, ha="right")
    ax.set_yticks(range(len(row_labels)), row_labels, fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    return fig


def _read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def training_curves(run_dirs: dict[str, str | Path]):
    """Training loss (eq. (13), per sample) and the validation selection metric against samples seen, one line
    per run (``{label: run_dir}``, reading ``curves/loss.jsonl`` and ``curves/valid.jsonl``)."""
    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10, 3.2))
    metric = None
    for label, run_dir in run_dirs.items():
        loss = _read_jsonl(Path(run_dir) / "curves" / "loss.jsonl")
        valid = _read_jsonl(Path(run_dir) / "curves" / "valid.jsonl")
        if loss:
            ax_loss.plot([r["samples"] for r in loss], [r["loss"] for r in loss], label=label, linewidth=1)
        if valid:
            metric = valid[0]["selection_metric"]
            ax_val.plot([r["samples"] for r in valid], [r["value"] for r in valid], marker="o", markersize=3,
                        label=label, linewidth=1)
    ax_loss.set_xlabel("training samples")
    ax_loss.set_ylabel("loss (eq. 13, summed over tokens)")
    ax_val.set_xlabel("training samples")
    ax_val.set_ylabel(f"valid {metric or 'selection metric'}")
    ax_loss.legend(fontsize=7)
    fig.tight_layout()
    return fig

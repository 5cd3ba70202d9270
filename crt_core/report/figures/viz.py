"""Figures: scenes with their boxes, sentence-length histograms. Matplotlib only; every function returns the
figure so notebooks can show it and save it under ``results/figures/``."""
from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any, Iterable

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle
from matplotlib.ticker import StrMethodFormatter

from crt_core.config import DataConfig
from crt_core.data.records import BBox, Scene
from crt_core.features.regions import crop_region, scene_context_boxes
from crt_core.model_config import nested_model_dict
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


SAVE_DPI = 110            # save_figure's resolution; also the notebooks' inline figure.dpi
MAX_WIDTH_PX = 1600       # a figure at most this wide reads at 100% zoom in JupyterLab


def saved_size_px(fig) -> tuple[int, int]:
    """(width, height) in pixels of ``fig`` as :func:`save_figure` writes it (tight bounding box at
    ``SAVE_DPI``), read back from the PNG header."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=SAVE_DPI, bbox_inches="tight")
    head = buffer.getvalue()[16:24]                      # the IHDR chunk's width and height fields
    return int.from_bytes(head[:4], "big"), int.from_bytes(head[4:], "big")


def save_figure(fig, name: str, folder: str | Path = "results/figures") -> Path:
    """Write ``fig`` as ``folder/name`` (PNG, ``SAVE_DPI``, tight bounding box)."""
    out = resolve(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.savefig(path, dpi=SAVE_DPI, bbox_inches="tight")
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


MAX_HEATMAP_INCHES = 6.4   # one square heatmap at most (704 px at SAVE_DPI), so two fit side by side


def heatmap(matrix, row_labels: list[str], col_labels: list[str], title: str, ax=None, cmap: str = "viridis", *,
            colorbar_label: str, xlabel: str = "key region (attended to)",
            ylabel: str = "query region (attending)", symmetric: bool = False):
    """A labelled heatmap of a (rows, cols) matrix, e.g. ω_G or ω over the regions: every row and column named,
    both axes labelled (by default the query/key reading of an attention map) and a labelled colour bar.
    ``symmetric`` centres the colour scale on 0 (for a signed quantity, with a diverging ``cmap``). A new figure
    is at most ``MAX_HEATMAP_INCHES`` wide."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (len(row_labels), len(col_labels)):
        raise ValueError(f"heatmap {title!r}: matrix {matrix.shape} for {len(row_labels)} row and "
                         f"{len(col_labels)} column labels")
    if ax is None:
        side = min(0.17 * max(len(col_labels), len(row_labels)) + 2.2, MAX_HEATMAP_INCHES)
        fig, ax = plt.subplots(figsize=(side + 0.9, side))
    else:
        fig = ax.figure
    limit = float(np.abs(matrix).max()) if symmetric and matrix.size else None
    im = ax.imshow(matrix, cmap=cmap, aspect="auto", vmin=-limit if limit else None, vmax=limit)
    ax.set_xticks(range(len(col_labels)), col_labels, rotation=90, fontsize=7)
    ax.set_yticks(range(len(row_labels)), row_labels, fontsize=7)
    ax.set_xlabel(xlabel, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.set_title(title, fontsize=10)
    bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    bar.set_label(colorbar_label, fontsize=9)
    bar.ax.tick_params(labelsize=8)
    fig.tight_layout()
    return fig


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file (a run's ``curves/*.jsonl``), [] when the file is absent."""
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


# the methods whose training loss adds an auxiliary term to eq. (13): its name and its weight's ModelConfig group and
# field
AUX_LOSSES = {"aben": ("attention-branch loss", ("aben", "att_loss")),
              "sat": ("doubly stochastic attention penalty", ("sat", "doubly_stochastic"))}


def run_aux_loss(run_dir: str | Path) -> tuple[str, str, Any] | None:
    """(method, what the run's auxiliary loss is, its weight) when the run's logged ``aux_loss`` is not all
    zero, else None; read from ``config.json`` (method, profile.model, flat or nested:
    :func:`crt_core.model_config.nested_model_dict`) and ``curves/loss.jsonl``."""
    run_dir = Path(run_dir)
    loss = read_jsonl(run_dir / "curves" / "loss.jsonl")
    if not any(r.get("aux_loss", 0) for r in loss):
        return None
    path = run_dir / "config.json"
    config = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    method = config.get("method", run_dir.name)
    name, field = AUX_LOSSES.get(method, ("auxiliary loss", None))
    if field is None:
        return method, name, "?"
    group, key = field
    weight = nested_model_dict(config.get("profile", {}).get("model", {})).get(group, {}).get(key, "?")
    return method, f"{name} (model.{group}.{key} = {weight})", weight


SAMPLES_FORMAT = StrMethodFormatter("{x:,.0f}")   # "25,000" on a training-samples axis

# How a validation curve's end is marked: why the run stopped (summary.json's stop_reason) and its best checkpoint.
STOP_MARKERS = {"patience": ("s", "stopped on its patience rule (plateau)"),
                "epoch_cap": ("^", "stopped on its epoch cap")}
BEST_MARKER = ("*", "the checkpoint it kept (best validation)")


def mark_stop(ax: Any, run_dir: str | Path, valid: list[dict[str, Any]], colour: str) -> None:
    """On ``ax``, a run's best validation point (a star) and its last one, marked by why the run stopped
    (:data:`STOP_MARKERS`; nothing when ``summary.json`` does not say)."""
    if not valid:
        return
    best = max(valid, key=lambda r: r["value"])
    ax.plot([best["samples"]], [best["value"]], marker=BEST_MARKER[0], markersize=11, color=colour,
            markeredgecolor="black", markeredgewidth=0.6, linestyle="none", zorder=5)
    summary = Path(run_dir) / "summary.json"
    reason = json.loads(summary.read_text(encoding="utf-8")).get("stop_reason") if summary.is_file() else None
    if reason in STOP_MARKERS:
        ax.plot([valid[-1]["samples"]], [valid[-1]["value"]], marker=STOP_MARKERS[reason][0], markersize=8,
                color="white", markeredgecolor=colour, markeredgewidth=1.8, linestyle="none", zorder=5)


def stop_legend_handles() -> list[Any]:
    """Legend entries for the markers of :func:`mark_stop`."""
    from_markers = [(BEST_MARKER[0], BEST_MARKER[1], "grey", "black")]
    from_markers += [(m, text, "white", "grey") for m, text in STOP_MARKERS.values()]
    return [plt.Line2D([], [], marker=m, linestyle="none", markersize=8, markerfacecolor=face, markeredgecolor=edge,
                       label=text) for m, text, face, edge in from_markers]


def training_curves(run_dirs: dict[str, str | Path], seed: int | None = None):
    """Two panels per run (``{label: run_dir}``, reading ``curves/loss.jsonl`` and ``curves/valid.jsonl``):
    left, the caption loss of eq. (13) per sample (summed over tokens) against training samples; right, the
    validation selection metric at each periodic evaluation. A run whose logged loss has a non-zero
    ``aux_loss`` part (:func:`run_aux_loss`; ABEN's attention-branch loss, SAT's doubly stochastic penalty) also
    gets its total training loss, dashed and named with its weight, so the two are not confused. Each validation
    curve marks its best point and its last one by why the run stopped (:func:`mark_stop`). One legend for both
    panels sits below them; ``seed`` names the seed the runs share in the title."""
    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10.5, 3.6))
    metric, xmax, totals = None, 0, []
    for k, (label, run_dir) in enumerate(run_dirs.items()):
        run_dir = Path(run_dir)
        colour = f"C{k}"
        loss = read_jsonl(run_dir / "curves" / "loss.jsonl")
        valid = read_jsonl(run_dir / "curves" / "valid.jsonl")
        if loss:
            x = [r["samples"] for r in loss]
            xmax = max(xmax, x[-1])
            ax_loss.plot(x, [r.get("caption_loss", r["loss"]) for r in loss], color=colour, linewidth=1.1,
                         label=label)
            aux = run_aux_loss(run_dir)
            if aux is not None:
                totals.append((x, [r["loss"] for r in loss], colour, f"{label}: caption + {aux[1]}"))
        if valid:
            metric = valid[0]["selection_metric"]
            xmax = max(xmax, valid[-1]["samples"])
            ax_val.plot([r["samples"] for r in valid], [r["value"] for r in valid], marker="o", markersize=3,
                        color=colour, linewidth=1.1, label=label if not loss else None)
            mark_stop(ax_val, run_dir, valid, colour)
    for x, y, colour, label in totals:       # after the solid lines, so the legend lists the methods first
        ax_loss.plot(x, y, color=colour, linewidth=0.9, linestyle="--", label=label)
    for ax in (ax_loss, ax_val):
        ax.set_xlabel("training samples")
        ax.set_xlim(0, max(xmax, 1) * 1.02)
        ax.xaxis.set_major_formatter(SAMPLES_FORMAT)
        ax.grid(alpha=0.3)
    ax_loss.set_ylabel("training loss per sample\n(eq. 13, summed over tokens)")
    ax_loss.set_title("caption loss (solid); total with an auxiliary loss (dashed)", fontsize=10)
    ax_val.set_ylabel(f"valid {metric or 'selection metric'}")
    ax_val.set_title("validation score at each periodic evaluation; where and why each run stopped", fontsize=10)
    handles, labels = ax_loss.get_legend_handles_labels()
    extra = [(h, lab) for h, lab in zip(*ax_val.get_legend_handles_labels()) if lab not in labels]
    handles, labels = handles + [h for h, _ in extra], labels + [lab for _, lab in extra]
    handles += stop_legend_handles()
    labels += [h.get_label() for h in stop_legend_handles()]
    if seed is not None:
        fig.suptitle(f"one run per method: seed {seed} only", fontsize=10)
    fig.tight_layout()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(run_dirs), 4),
               fontsize=9, frameon=False)
    return fig

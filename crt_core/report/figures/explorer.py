"""One query at a time: a (scene, target, destination) of a run's test data decoded and drawn, and the small
interactive explorer of notebook 05 built on it (ipywidgets when present).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import matplotlib.pyplot as plt

from crt_core.data.records import DEST_CODES, Sample, Scene
from crt_core.data.vocab import Vocabulary
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.report.figures.attention_viz import TokenAttention, scene_image, token_attention, token_attention_figure


def sample_batch(store: Any, image_file: str, object_index: int, dest: str | None = None) -> FeatureBatch:
    """The one-sample FeatureBatch of (image, object) from a run's FeatureStore; ``dest`` asks for another
    destination bin than the annotated one (the bin's stored crop feature and box replace region 1)."""
    sample = Sample(image_file, object_index, 0)
    batch = store.batch([sample])
    if dest is None:
        return batch
    if dest not in DEST_CODES:
        raise ValueError(f"dest must be one of {DEST_CODES}, got {dest!r}")
    images = getattr(store, "images", None)
    if images is None or image_file not in images:
        raise ValueError(f"{type(store).__name__} has no per-bin features for {image_file!r}; cannot change the "
                         f"destination")
    f = images[image_file]
    d = DEST_CODES.index(dest)
    batch.region_feats[0, 1] = f.bin_feats[d].float()
    batch.region_boxes[0, 1] = f.bin_boxes[d].float()
    return batch


@dataclass
class Query:
    """One rendering of the explorer: the sentence and its figure."""

    image_file: str
    object_index: int
    dest: str
    attention: TokenAttention
    figure: Any


def render_query(model: CaptionModel, store: Any, vocab: Vocabulary, scene: Scene, object_index: int,
                 max_len: int, dest: str | None = None, data_dir: str | Path | None = None) -> Query:
    """Decode (scene, target, destination) greedily and draw its per-token attention
    (:func:`.attention_viz.token_attention_figure`: shares by role, weights by region, the scene)."""
    dest = dest or scene.objects[object_index].dest_box
    batch = sample_batch(store, scene.image_file, object_index, dest)
    att = token_attention(model, batch, vocab, max_len)
    image = scene_image(scene, data_dir)
    fig = token_attention_figure(image, att)
    return Query(scene.image_file, object_index, dest, att, fig)


HEADLESS_ENV = "CRT_HEADLESS"   # set to 1 by crt reproduce: no interactive widget in executed notebooks


def explorer(model: CaptionModel, store: Any, vocab: Vocabulary, scenes: Sequence[Scene],
             max_len: int, data_dir: str | Path | None = None,
             interactive: bool | None = None) -> Any:
    """An ipywidgets explorer: pick a scene, a target and a destination; see the sentence and its attention.

    It always shows one static rendering first (the first scene's first object), so a headless run (papermill,
    nbval) or a missing ipywidgets still gives a figure; then, when ipywidgets imports and ``interactive`` is
    not False, it returns the widget (``None`` otherwise, after saying why). ``interactive=None`` means True,
    except under the main job (``crt reproduce`` sets ``CRT_HEADLESS=1``), whose executed notebooks get
    committed and keep no widget state.
    """
    if not scenes:
        raise ValueError("explorer: no scenes")
    first = render_query(model, store, vocab, scenes[0], 0, max_len, data_dir=data_dir)
    print(f"static rendering: {first.image_file} object 0 → destination {first.dest}: “{first.attention.sentence}”")
    _display(first.figure)
    plt.close(first.figure)
    if interactive is None and os.environ.get(HEADLESS_ENV) == "1":
        interactive = False
    if interactive is False:
        print("explorer: interactive=False; open the notebook in JupyterLab for the interactive version")
        return None
    try:
        import ipywidgets as widgets
    except ImportError:
        print("explorer: ipywidgets is not installed; the explorer is interactive (pip install ipywidgets); "
              "showing the static rendering only")
        return None
    by_name = {s.image_file: s for s in scenes}
    scene_w = widgets.Dropdown(options=list(by_name), value=scenes[0].image_file, description="scene")
    target_w = widgets.Dropdown(options=list(range(len(scenes[0].objects))), value=0, description="target")
    dest_w = widgets.ToggleButtons(options=list(DEST_CODES), value=first.dest, description="destination")
    out = widgets.Output()

    def refresh(*_: Any) -> None:
        scene = by_name[scene_w.value]
        with out:
            out.clear_output(wait=True)
            q = render_query(model, store, vocab, scene, int(target_w.value), max_len, dest=dest_w.value,
                             data_dir=data_dir)
            print(f"“{q.attention.sentence}”")
            _display(q.figure)
            plt.close(q.figure)

    def scene_changed(*_: Any) -> None:
        target_w.options = list(range(len(by_name[scene_w.value].objects)))
        target_w.value = 0
        refresh()

    scene_w.observe(scene_changed, names="value")
    target_w.observe(refresh, names="value")
    dest_w.observe(refresh, names="value")
    print("explorer: interactive; change the scene, target or destination above the plot (needs a live kernel)")
    return widgets.VBox([widgets.HBox([scene_w, target_w]), dest_w, out])


def _display(fig: Any) -> None:
    try:
        from IPython.display import display
    except ImportError:
        return
    display(fig)

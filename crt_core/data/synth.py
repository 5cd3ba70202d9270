"""The synthetic PFN-PIC: the embedded default dataset, in exactly the official layout (docs/design.md §4)::

    out_dir/en.train.jsonl        data_cfg.train_images images
    out_dir/en.validation.jsonl   data_cfg.test_images images (20 in the default profile, like PFN-PIC)
    out_dir/image_file/1.png ...  numbered across both files
    out_dir/bins.json             the pixel boxes of the four drawn bins
    out_dir/synthetic_stats.json  dataset statistics and the generator's settings

Each object's generator metadata sits under its ``"synthetic"`` key (category, colours, bin, ambiguity and, per
instruction, the annotator style, the spatial expression used and the noise applied); readers never need it.

Every image is generated from its own ``numpy`` Generator seeded with ``SeedSequence([seed, image_number])``, so
images are independent and the same seed gives byte-identical files.
"""
from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm import tqdm

from crt_core.config import DataConfig
from crt_core.errors import UserError
from crt_core.data.bins import BINS_FILE
from crt_core.data.ownership import NotOurFolder, check_generation_target, mark_as_ours
from crt_core.data.records import DEST_CODES, BBox, Scene, SceneObject
from crt_core.data.stats import dataset_statistics
from crt_core.data.synth_language import (INSTRUCTIONS_PER_OBJECT, NOISE_RATES, STYLES, SceneItem, language_settings,
                                          lookalikes, referring_options, write_scene_instructions)
from crt_core.data.synth_objects import PATTERNS, SCALE_RANGE
from crt_core.data.synth_scene import (CATEGORIES, COLOURS, MAX_OBJECTS, MIN_OBJECTS, BinLayout, ObjectSpec,
                                       assign_bins, compose_scene, default_bin_layout, place_objects, render_sprite,
                                       sample_colours, sample_object_types, sprite_bbox)

TRAIN_FILE, TEST_FILE, IMAGE_DIR, STATS_FILE = "en.train.jsonl", "en.validation.jsonl", "image_file", \
    "synthetic_stats.json"
DUPLICATE_RATE = 0.10           # P(an object copies the type of an earlier one): look-alikes for ~30 % of objects
PNG_COMPRESS_LEVEL = 3          # zlib level: fast, and the bytes are still deterministic
MAX_RECOLOUR_ROUNDS = 10
# Bumped whenever the generator's output changes; recorded in the data stamp so stale data is regenerated.
# 1: 16 categories, flat colours; 2: 26 categories, patterns/shine/sizes, crowd-like language and noise;
# 3: per-object look (shared name, salience), horizontal-first bin phrasings, varied source links, fewer sources.
GENERATOR_VERSION = 3


def _r4(v: float) -> float:
    return round(float(v), 4)


def _items(specs: list[ObjectSpec]) -> list[SceneItem]:
    return [SceneItem(s.category, s.colours, s.bin, s.bbox, pattern=s.pattern, shiny=s.shiny, size=s.size,  # type: ignore[arg-type]
                      label=s.label) for s in specs]


def make_scene(rng: np.random.Generator, layout: BinLayout, image_number: int
               ) -> tuple[Scene, Image.Image]:
    """One synthetic image and its annotations (every object annotated)."""
    n = int(rng.integers(MIN_OBJECTS, MAX_OBJECTS + 1))
    types = sample_object_types(rng, n, DUPLICATE_RATE)
    bins = assign_bins(rng, n)
    specs = [ObjectSpec(cat, colours, label, b, pattern=pattern, shiny=shiny)
             for (cat, colours, label, pattern, shiny), b in zip(types, bins)]
    place_objects(rng, layout, specs)
    angle = float(rng.uniform(0, 2 * np.pi))
    light = (float(np.cos(angle)), float(np.sin(angle)))
    sprites = [render_sprite(rng, s, light) for s in specs]
    for s, sp in zip(specs, sprites):
        s.bbox = sprite_bbox(s, sp, layout.width, layout.height)
    # A look-alike that no spatial expression can single out (e.g. the middle one of three in a row) is recoloured
    # to a colour its category does not have in the scene, so every instruction can be true.
    for _ in range(MAX_RECOLOUR_ROUNDS):
        items = _items(specs)
        stuck = [i for i in range(n) if lookalikes(items, i) and not referring_options(items, i)]
        if not stuck:
            break
        i = stuck[0]
        used = tuple(c for s in specs if s.category == specs[i].category for c in s.colours)
        specs[i].colours = sample_colours(rng, CATEGORIES[specs[i].category], exclude_main=used)
        specs[i].shiny = specs[i].shiny and specs[i].colours[0] == "silver"
        specs[i].pattern = specs[i].pattern if len(specs[i].colours) > 1 else None
        sprites[i] = render_sprite(rng, specs[i], light)
        specs[i].bbox = sprite_bbox(specs[i], sprites[i], layout.width, layout.height)
    else:
        raise RuntimeError(f"image {image_number}: could not make every look-alike describable")
    items = _items(specs)
    written = write_scene_instructions(rng, items)
    image = compose_scene(rng, layout, specs, sprites)
    objects = []
    for i, (s, (dest, texts, metas, _options)) in enumerate(zip(specs, written)):
        b = s.bbox
        assert b is not None
        looks = lookalikes(items, i)
        meta = {"category": s.category, "colours": list(s.colours), "label_stripe": s.label, "bin": s.bin,
                "pattern": s.pattern, "shiny": s.shiny, "size": s.size,
                "ambiguous": bool(looks), "lookalikes": len(looks), "angle": _r4(s.angle), "scale": _r4(s.scale),
                "instructions": metas}
        objects.append(SceneObject(bbox=BBox(_r4(b.x), _r4(b.y), _r4(b.width), _r4(b.height)), dest_box=dest,
                                   instructions=texts, extra={"synthetic": meta}))
    scene = Scene(image_file=f"{image_number}.png", pcd_file=f"{image_number}.pcd", objects=objects)
    return scene, image


def _check_config(cfg: DataConfig) -> None:
    for name in ("train_images", "test_images", "image_width", "image_height"):
        v = getattr(cfg, name)
        if not isinstance(v, int) or v <= 0:
            raise UserError(f"data.{name}={v!r}: must be a positive integer for synthetic data")


def bins_json(layout: BinLayout) -> dict[str, Any]:
    return {"bins": {code: {k: _r4(v) for k, v in layout.outer[code].to_json().items()} for code in DEST_CODES}}


def generator_settings(cfg: DataConfig, seed: int) -> dict[str, Any]:
    """What the data was made with (stored in synthetic_stats.json)."""
    return {"generator_version": GENERATOR_VERSION, "seed": seed, "train_images": cfg.train_images, "test_images": cfg.test_images,
            "image_width": cfg.image_width, "image_height": cfg.image_height,
            "objects_per_image": [MIN_OBJECTS, MAX_OBJECTS], "categories": list(CATEGORIES),
            "colours": list(COLOURS), "styles": [s.id for s in STYLES], "noise_rates": dict(NOISE_RATES),
            "instructions_per_object": {str(k): v for k, v in INSTRUCTIONS_PER_OBJECT.items()},
            "duplicate_rate": DUPLICATE_RATE, "patterns": list(PATTERNS), "scale_range": list(SCALE_RANGE),
            **language_settings()}


STAMP_FILE = "synthetic_config.json"


def synth_stamp(cfg: DataConfig, seed: int) -> dict[str, Any]:
    """What a generated folder's stamp (``synthetic_config.json``) must hold for the data to be reused: the sizes,
    the seed and :data:`GENERATOR_VERSION` (a newer generator regenerates stale data)."""
    return {"train_images": cfg.train_images, "test_images": cfg.test_images, "image_width": cfg.image_width,
            "image_height": cfg.image_height, "seed": seed, "generator_version": GENERATOR_VERSION}


def check_same_settings(out: Path, stamp: dict[str, Any]) -> None:
    """A complete synthetic folder (its stamp written) made with other settings is never regenerated in place:
    every run trained on it points at it. :class:`NotOurFolder` naming the fields that differ."""
    stamp_file = out / STAMP_FILE
    if not stamp_file.is_file():
        return
    try:
        saved = json.loads(stamp_file.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        saved = {}
    if not isinstance(saved, dict):
        saved = {}
    differ = [f"{k}: {saved.get(k)!r} there, {v!r} asked" for k, v in stamp.items() if saved.get(k) != v]
    if differ:
        raise NotOurFolder(f"{stamp_file}: {out} holds synthetic data made with other settings ({'; '.join(differ)})"
                           f"; runs trained on it would point at different data if it were regenerated. Set "
                           f"data.data_root (--set data.data_root=DIR, or --out) to a new folder, or delete {out} "
                           f"to regenerate it")


def generate_dataset(out_dir: str | Path, data_cfg: DataConfig, seed: int, progress: bool = True) -> dict:
    """Write the synthetic PFN-PIC to ``out_dir`` and return its statistics plus timing.

    ``out_dir`` must be absent, empty or made by this generator (:mod:`.ownership`), else
    :class:`~.ownership.NotOurFolder`. Numbered PNGs in ``out_dir/image_file`` beyond this dataset's images (left by an earlier, larger run) are
    removed so the folder holds exactly this dataset."""

    _check_config(data_cfg)
    out = Path(out_dir)
    check_generation_target(out)     # never overwrite a folder the generator did not make (a user's data)
    check_same_settings(out, synth_stamp(data_cfg, seed))
    mark_as_ours(out)
    img_dir = out / IMAGE_DIR
    img_dir.mkdir(parents=True, exist_ok=True)
    layout = default_bin_layout(data_cfg.image_width, data_cfg.image_height)
    total = data_cfg.train_images + data_cfg.test_images
    start = time.perf_counter()
    scenes: list[Scene] = []
    numbers = range(1, total + 1)
    if progress:
        numbers = tqdm(numbers, desc="synthetic PFN-PIC", unit="img")
    for k in numbers:
        rng = np.random.default_rng(np.random.SeedSequence([seed, k]))
        scene, image = make_scene(rng, layout, k)
        image.save(img_dir / scene.image_file, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        scenes.append(scene)
    for f in img_dir.iterdir():
        m = re.fullmatch(r"(\d+)\.png", f.name)
        if m and int(m.group(1)) > total:
            f.unlink()
    train, test = scenes[: data_cfg.train_images], scenes[data_cfg.train_images:]
    for name, part in ((TRAIN_FILE, train), (TEST_FILE, test)):
        text = "".join(json.dumps(s.to_json(), ensure_ascii=False) + "\n" for s in part)
        (out / name).write_text(text, encoding="utf-8")
    (out / BINS_FILE).write_text(json.dumps(bins_json(layout), indent=1) + "\n", encoding="utf-8")
    elapsed = time.perf_counter() - start
    stats = {"en.train": dataset_statistics(train), "en.validation": dataset_statistics(test),
             "generator": generator_settings(data_cfg, seed)}
    (out / STATS_FILE).write_text(json.dumps(stats, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    stamp = out / STAMP_FILE             # last: a folder with this stamp is complete and is reused as it is
    tmp = stamp.with_suffix(".tmp")
    tmp.write_text(json.dumps(synth_stamp(data_cfg, seed), sort_keys=True), encoding="utf-8")
    tmp.replace(stamp)
    return {"out_dir": str(out), "images": total, "seconds": round(elapsed, 2),
            "images_per_minute": round(60.0 * total / max(elapsed, 1e-9), 1), "stats": stats}

"""The synthetic PFN-PIC generator: layout, determinism, schema, and that its language is true of the scene."""
from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from crt_core.config import get_profile
from crt_core.data.bins import load_bin_layout
from crt_core.data.records import DEST_CODES, BBox
from crt_core.data.synth import STATS_FILE, generate_dataset
from crt_core.data.synth_language import (AMBIGUITY_NOISE, CATEGORY_WORDS, NOISE_RATES, STYLES, SceneItem,
                                          destination_phrasings, extreme_directions, find_neighbour, matches,
                                          referring_options, typo)
from crt_core.data.synth_lexicon import COLOUR_ALIASES, FRAMES, PATTERN_WITH, PATTERN_WORDS, SHINE_WORDS, SIZE_WORDS
from crt_core.data.synth_scene import CATEGORIES, COLOURS, MAX_OBJECTS, MIN_OBJECTS, rectangles_overlap, _corners

SMALL = replace(get_profile("smoke").data, train_images=6, test_images=3)
SEED = 3


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth-small")
    generate_dataset(out, SMALL, seed=SEED, progress=False)
    return out


def _records(folder: Path) -> list[dict]:
    recs = []
    for name in ("en.train.jsonl", "en.validation.jsonl"):
        recs += [json.loads(line) for line in (folder / name).read_text(encoding="utf-8").splitlines()]
    return recs


def _key(obj: dict) -> tuple[str, frozenset[str]]:
    return obj["synthetic"]["category"], frozenset(obj["synthetic"]["colours"])


def _centre(obj: dict) -> tuple[float, float]:
    b = obj["bbox"]
    return b["x"] + b["width"] / 2, b["y"] + b["height"] / 2


def test_layout_and_counts(small_dataset: Path) -> None:
    files = sorted(p.name for p in (small_dataset / "image_file").iterdir())
    assert files == sorted(f"{k}.png" for k in range(1, 10))
    train = (small_dataset / "en.train.jsonl").read_text(encoding="utf-8").splitlines()
    test = (small_dataset / "en.validation.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(train) == 6 and len(test) == 3
    assert [json.loads(line)["image_file"] for line in train + test] == [f"{k}.png" for k in range(1, 10)]
    assert json.loads(train[0])["pcd_file"] == "1.pcd"
    from PIL import Image
    with Image.open(small_dataset / "image_file" / "1.png") as im:
        assert im.size == (SMALL.image_width, SMALL.image_height) and im.mode == "RGB"
    stats = json.loads((small_dataset / STATS_FILE).read_text(encoding="utf-8"))
    assert stats["en.train"]["images"] == 6 and stats["en.validation"]["images"] == 3
    assert stats["generator"]["noise_rates"] == NOISE_RATES


def test_same_seed_same_bytes_other_seed_differs(small_dataset: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    generate_dataset(again, SMALL, seed=SEED, progress=False)
    for rel in ["en.train.jsonl", "en.validation.jsonl", "bins.json", STATS_FILE] + \
               [f"image_file/{k}.png" for k in range(1, 10)]:
        assert (again / rel).read_bytes() == (small_dataset / rel).read_bytes(), rel
    other = tmp_path / "other"
    generate_dataset(other, replace(SMALL, train_images=1, test_images=1), seed=SEED + 1, progress=False)
    assert (other / "image_file/1.png").read_bytes() != (small_dataset / "image_file/1.png").read_bytes()


def test_images_do_not_depend_on_dataset_size(small_dataset: Path, tmp_path: Path) -> None:
    """Per-image seeding: image 2 of a 2-image dataset is image 2 of the 9-image one."""
    generate_dataset(tmp_path, replace(SMALL, train_images=2, test_images=1), seed=SEED, progress=False)
    assert (tmp_path / "image_file/2.png").read_bytes() == (small_dataset / "image_file/2.png").read_bytes()
    assert json.loads((tmp_path / "en.train.jsonl").read_text().splitlines()[1]) == _records(small_dataset)[1]


def test_stale_numbered_images_are_removed(tmp_path: Path) -> None:
    from crt_core.data.ownership import mark_as_ours

    mark_as_ours(tmp_path)          # a folder an earlier, larger generation made
    (tmp_path / "image_file").mkdir()
    (tmp_path / "image_file" / "7.png").write_bytes(b"old")
    (tmp_path / "image_file" / "notes.txt").write_text("keep")
    generate_dataset(tmp_path, replace(SMALL, train_images=1, test_images=1), seed=0, progress=False)
    assert sorted(p.name for p in (tmp_path / "image_file").iterdir()) == ["1.png", "2.png", "notes.txt"]


def test_schema_boxes_bins_and_destinations(small_dataset: Path) -> None:
    bins = load_bin_layout(small_dataset, SMALL.image_width, SMALL.image_height)
    spec = json.loads((small_dataset / "bins.json").read_text())
    assert set(spec["bins"]) == set(DEST_CODES)
    for rec in _records(small_dataset):
        assert MIN_OBJECTS <= len(rec["objects"]) <= MAX_OBJECTS
        for obj in rec["objects"]:
            assert list(obj)[:3] == ["dest_box", "bbox", "instructions"]
            b = obj["bbox"]
            assert all(v == round(v, 4) for v in b.values())
            assert b["width"] > 0 and b["height"] > 0
            assert 0 <= b["x"] and b["x"] + b["width"] <= SMALL.image_width
            assert 0 <= b["y"] and b["y"] + b["height"] <= SMALL.image_height
            src = obj["synthetic"]["bin"]
            x0, y0, x1, y1 = bins[src].xyxy                 # every object lies inside its bin
            assert x0 <= b["x"] and b["x"] + b["width"] <= x1 and y0 <= b["y"] and b["y"] + b["height"] <= y1
            assert obj["dest_box"] in DEST_CODES and obj["dest_box"] != src
            assert obj["instructions"] and all(t.strip() for t in obj["instructions"])
            metas = obj["synthetic"]["instructions"]
            assert len(metas) == len(obj["instructions"])
            assert len({m["style"] for m in metas}) == len(metas)   # distinct annotators per object


def test_reader_and_validator_accept_the_output(small_dataset: Path) -> None:
    from crt_core.data.pfnpic import read_jsonl
    from crt_core.data.validate import validate_dataset

    scenes = read_jsonl(small_dataset / "en.train.jsonl")
    assert len(scenes) == 6 and scenes[0].objects[0].extra["synthetic"]["category"] in CATEGORIES
    report = validate_dataset(small_dataset)
    assert report.errors == [], [str(p) for p in report.errors]


def test_variety_of_categories_colours_and_look_alikes(small_dataset: Path) -> None:
    assert len(CATEGORIES) >= 24 and len(COLOURS) >= 10
    objs = [o for r in _records(small_dataset) for o in r["objects"]]
    cats = {o["synthetic"]["category"] for o in objs}
    cols = {c for o in objs for c in o["synthetic"]["colours"]}
    assert len(cats) >= 12 and len(cols) >= 10
    assert any(len(o["synthetic"]["colours"]) == 2 for o in objs)
    ambiguous = [o["synthetic"]["ambiguous"] for o in objs]
    assert 0.15 <= sum(ambiguous) / len(ambiguous) <= 0.45
    for rec in _records(small_dataset):     # the flag matches the scene
        keys = [_key(o) for o in rec["objects"]]
        for o, k in zip(rec["objects"], keys):
            assert o["synthetic"]["ambiguous"] == (keys.count(k) > 1)
            assert o["synthetic"]["lookalikes"] == keys.count(k) - 1


def _resolve(rec: dict, i: int, meta: dict) -> list[int]:
    """Which objects the instruction's description plus its spatial expression could mean (re-derived here)."""
    objs = rec["objects"]
    cands = [j for j, o in enumerate(objs) if _key(o) == _key(objs[i])]
    kind, ref = meta["spatial"], meta["referring"]
    if kind in ("bin", "position"):
        cands = [j for j in cands if objs[j]["synthetic"]["bin"] == ref["bin"]]
    if kind in ("position", "extreme"):
        axis, sign = {"left": (0, 1), "right": (0, -1), "top": (1, 1), "bottom": (1, -1)}[ref["direction"]]
        best = min(cands, key=lambda j: sign * _centre(objs[j])[axis])
        rest = [sign * _centre(objs[j])[axis] for j in cands if j != best]
        assert not rest or sign * _centre(objs[best])[axis] < min(rest)
        assert ref["group"] == len(cands)
        cands = [best]
    if kind == "neighbour":
        n = ref["neighbour"]
        assert n != i and [_key(o) for o in objs].count(_key(objs[n])) == 1   # a distinctive neighbour
        nx, ny = _centre(objs[n])
        cands = [min(cands, key=lambda j: math.dist(_centre(objs[j]), (nx, ny)))]
        if ref["direction"] is not None:
            dx, dy = _centre(objs[i])[0] - nx, _centre(objs[i])[1] - ny
            assert {"left": dx < 0, "right": dx > 0, "above": dy < 0, "below": dy > 0}[ref["direction"]]
    return cands


def test_spatial_expressions_are_used_and_true(small_dataset: Path) -> None:
    n_ambiguous = n_checked = 0
    kinds = set()
    for rec in _records(small_dataset):
        for i, obj in enumerate(rec["objects"]):
            for text, meta in zip(obj["instructions"], obj["synthetic"]["instructions"]):
                if obj["synthetic"]["ambiguous"]:
                    # every look-alike gets one, except the recorded "no_disambiguation" noise
                    assert (meta["spatial"] is None) == ("no_disambiguation" in meta["noise"]), text
                    n_ambiguous += 1
                if meta["spatial"] is None:
                    continue
                kinds.add(meta["spatial"])
                if "wrong_spatial" in meta["noise"]:              # recorded noise: the expression is false
                    try:
                        assert _resolve(rec, i, meta) != [i], text
                    except AssertionError:
                        pass
                    continue
                assert _resolve(rec, i, meta) == [i], text         # it singles the target out
                n_checked += 1
                if meta["spatial"] == "neighbour" and not meta["noise"]:
                    nb = rec["objects"][meta["referring"]["neighbour"]]
                    words = CATEGORY_WORDS[nb["synthetic"]["category"]]
                    assert any(w in text.lower() for w in words), text
    assert n_ambiguous > 20 and n_checked >= 0.6 * n_ambiguous     # most are resolved (the rest: stated noise)
    assert kinds == {"bin", "position", "extreme", "neighbour"}


_DEST = re.compile(r"(top|upper|bottom|lower)(?:most)?[ -](left|right)|(left|right)[ -](top|upper|bottom|lower)")
_ALIAS = {a: c for c, names in COLOUR_ALIASES.items() for a in names}


def _colours_said(low: str) -> set[str]:
    said = {c for c in COLOURS if re.search(rf"\b{c}\b", low)}
    return said | {c for a, c in _ALIAS.items() if re.search(rf"\b{re.escape(a)}\b", low)}


def test_destination_colour_and_category_words_match_the_metadata(small_dataset: Path) -> None:
    n = 0
    for rec in _records(small_dataset):
        for obj in rec["objects"]:
            syn = obj["synthetic"]
            for text, meta in zip(obj["instructions"], syn["instructions"]):
                low = text.lower()
                if meta["noise"]:
                    continue
                places = _DEST.findall(low)
                assert places, text
                v, h, h2, v2 = places[-1]                           # the destination comes last
                v, h = (v, h) if v else (v2, h2)                    # "the left top box": either order
                assert ("t" if v in ("top", "upper") else "b") + h[0] == obj["dest_box"], text
                if "category" in meta["attributes"]:
                    assert any(w in low for w in CATEGORY_WORDS[syn["category"]]), text
                if meta["colour"] == "full":
                    assert set(syn["colours"]) <= _colours_said(low), text
                n += 1
    assert n > 300


def test_noise_is_recorded_and_near_its_rates(tmp_path: Path) -> None:
    generate_dataset(tmp_path, replace(SMALL, train_images=24, test_images=1, image_width=160, image_height=126),
                     seed=0, progress=False)
    metas = [m for r in _records(tmp_path) for o in r["objects"] for m in o["synthetic"]["instructions"]]
    assert len(metas) > 1500
    for name, rate in NOISE_RATES.items():
        got = sum(name in m["noise"] for m in metas) / len(metas)
        assert rate / 3 < got < rate * 2.5, (name, got)
    for r in _records(tmp_path):
        for o in r["objects"]:
            for text, m in zip(o["instructions"], o["synthetic"]["instructions"]):
                if "missing_destination" in m["noise"] and not m["source_location"]:
                    assert not _DEST.search(text.lower().replace("  ", " ")), text


def _item(cat: str, colour: str, code: str, cx: float, cy: float, size: float = 20.0) -> SceneItem:
    return SceneItem(cat, (colour,), code, BBox(cx - size / 2, cy - size / 2, size, size))


def test_referring_options_on_a_hand_made_scene() -> None:
    items = [_item("can", "red", "tl", 50, 50), _item("can", "red", "tl", 120, 52),
             _item("bottle", "yellow", "tl", 80, 55), _item("can", "red", "br", 400, 300)]
    assert {o.kind for o in referring_options(items, 2)} == set()          # unique: needs nothing
    opts0 = {(o.kind, o.detail.get("direction")) for o in referring_options(items, 0)}
    assert ("position", "left") in opts0 and ("extreme", "left") in opts0
    assert ("bin", None) not in opts0                                      # its bin holds a look-alike
    assert ("bin", None) in {(o.kind, o.detail.get("direction")) for o in referring_options(items, 3)}
    # the bottle is about equally near both tl cans: not a neighbour that tells them apart
    assert find_neighbour(items, 0, [1, 3]) is None
    items[2] = _item("bottle", "yellow", "tl", 50, 78)
    assert find_neighbour(items, 0, [1, 3]) == (0 + 2, "above")
    assert extreme_directions(items[0], [items[1]])[0][0] == "left"


def test_rectangle_overlap_and_typo() -> None:
    a = _corners(0, 0, 10, 4, 0)
    assert rectangles_overlap(a, _corners(3, 0, 10, 4, 0))
    assert not rectangles_overlap(a, _corners(5, 0, 10, 4, 0))
    assert rectangles_overlap(a, _corners(4.5, 0, 10, 4, 45))
    rng = np.random.default_rng(0)
    s = "move the red can to the top left box"
    outs = {typo(rng, s) for _ in range(20)}
    assert s not in outs and all(len(o.split()) == len(s.split()) for o in outs)


def test_bad_config_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="image_width"):
        generate_dataset(tmp_path, replace(SMALL, image_width=0), seed=0, progress=False)
    with pytest.raises(ValueError, match="test_images"):
        generate_dataset(tmp_path, replace(SMALL, test_images=-1), seed=0, progress=False)


def test_attributes_said_are_true_and_matching_is_recorded(small_dataset: Path) -> None:
    """Size, pattern, shine and label words appear only for objects that have them; the recorded number of
    matching objects re-derives from the scene; unique references are those that single the target out."""
    n = {"size": 0, "pattern": 0, "shiny": 0, "label": 0}
    for rec in _records(small_dataset):
        items = [SceneItem(o["synthetic"]["category"], tuple(o["synthetic"]["colours"]), o["synthetic"]["bin"],
                           BBox(**o["bbox"]), pattern=o["synthetic"]["pattern"], shiny=o["synthetic"]["shiny"],
                           size=o["synthetic"]["size"], label=o["synthetic"]["label_stripe"]) for o in rec["objects"]]
        for i, obj in enumerate(rec["objects"]):
            syn = obj["synthetic"]
            for text, meta in zip(obj["instructions"], syn["instructions"]):
                low = text.lower()
                attrs = set(meta["attributes"])
                for a in attrs & set(n):
                    n[a] += 1
                if "size" in attrs:
                    assert syn["size"] is not None, text
                    if not meta["noise"]:
                        assert any(re.search(rf"\b{w}\b", low) for w in SIZE_WORDS[syn["size"]]), text
                if "pattern" in attrs:
                    assert syn["pattern"] is not None, text
                    words = list(PATTERN_WORDS[syn["pattern"]]) + [w.split(" ")[-1].strip("{}")
                                                                   for w in PATTERN_WITH[syn["pattern"]]]
                    if not meta["noise"]:
                        assert any(w in low for w in words if w != "c"), text
                if "shiny" in attrs:
                    assert syn["shiny"] and syn["colours"][0] == "silver", text
                    if not meta["noise"]:
                        assert any(w in low for w in SHINE_WORDS), text
                if "label" in attrs:
                    assert syn["label_stripe"], text
                if meta["colour"] == "wrong":
                    continue
                said = {"category": syn["category"] if "category" in attrs else None,
                        "size": syn["size"] if "size" in attrs else None,
                        "pattern": syn["pattern"] if "pattern" in attrs else None,
                        "shiny": "shiny" in attrs, "label": "label" in attrs,
                        "colours": {"full": syn["colours"], "seen_white": syn["colours"],
                                    "main": syn["colours"][:1]}.get(meta["colour"], [])}
                if "shape" in attrs:
                    continue                       # the shape word used is not stored; see test below
                fits = matches(items, said)
                assert i in fits and len(fits) == meta["matching_objects"], text
                if meta["matching_objects"] == 1:
                    assert meta["unique"], text
                if "no_disambiguation" in meta["noise"] and meta["matching_objects"] > 1:
                    assert not meta["unique"], text
    assert all(v > 0 for v in n.values()), n


def test_language_variety_settings() -> None:
    assert destination_phrasings() >= 40 and len(FRAMES) >= 30 and len(STYLES) >= 20
    assert {s.archetype for s in STYLES} >= {"terse", "verbose", "polite", "redundant", "misspelling-prone"}
    assert 0 < AMBIGUITY_NOISE["no_disambiguation"] < 0.5 and 0 < AMBIGUITY_NOISE["wrong_spatial"] < 0.2


def test_a_synthetic_folder_of_other_settings_is_refused_not_regenerated(tmp_path: Path) -> None:
    """Every run trained on a data folder points at it: a complete folder made by another generator version or
    with other sizes is refused (naming the field), never regenerated in place."""
    from crt_core.data import synth
    from crt_core.data.ownership import NotOurFolder
    from crt_core.data.prepare import STAMP, ensure_dataset

    cfg = replace(SMALL, train_images=2, test_images=1, data_root=str(tmp_path / "d"))
    root = ensure_dataset(cfg, seed=0, progress=False)
    stamp = json.loads((root / STAMP).read_text())
    assert stamp["generator_version"] == synth.GENERATOR_VERSION
    (root / "en.train.jsonl").write_text("stale\n")
    ensure_dataset(cfg, seed=0, progress=False)                     # same settings: reused as it is
    assert (root / "en.train.jsonl").read_text() == "stale\n"
    (root / STAMP).write_text(json.dumps({**stamp, "generator_version": synth.GENERATOR_VERSION - 1}))
    with pytest.raises(NotOurFolder, match="generator_version"):
        ensure_dataset(cfg, seed=0, progress=False)                 # older generator: refused
    assert (root / "en.train.jsonl").read_text() == "stale\n"      # nothing written
    (root / STAMP).write_text(json.dumps(stamp))
    with pytest.raises(NotOurFolder, match="train_images: 2 there, 3 asked"):
        ensure_dataset(replace(cfg, train_images=3), seed=0, progress=False)
    assert (root / "en.train.jsonl").read_text() == "stale\n"


def test_a_folder_written_by_crt_data_synth_is_reused_by_training(tmp_path):
    """``crt data synth --out X`` then ``crt train --set data.data_root=X`` must not generate X again."""
    import dataclasses

    from crt_core.config import get_profile
    from crt_core.data.prepare import ensure_dataset

    cfg = dataclasses.replace(get_profile("smoke").data, data_root=str(tmp_path / "syn"))
    generate_dataset(tmp_path / "syn", cfg, seed=0, progress=False)
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "syn").rglob("*") if p.is_file()}
    assert ensure_dataset(cfg, seed=0, progress=False) == tmp_path / "syn"
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "syn").rglob("*") if p.is_file()} == before

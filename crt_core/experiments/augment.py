"""Dataset augmentation (``crt augment``), the paper's stated purpose (Kambara & Sugiura 2021, section I:
"augment the dataset"): N generated instructions per (object, possible destination), as a PFN-PIC dataset.

**Augmentation** (:func:`augment_dataset`). For every object of a split and every *possible* destination (every
bin but the one the object lies in), N instructions are drawn (nucleus sampling by default), deduplicated, and
filtered: a sentence whose parsed destination (``destination.parse_destination``) is another bin, or none, is
dropped and counted. The object's bin is the synthetic metadata's ``bin`` when present; the real PFN-PIC has no
such field, so there it is every bin whose box contains the object's centre (no bin is excluded when none does).

The output folder is a complete PFN-PIC dataset that ``crt data validate`` accepts:

- ``OUT/en.train.jsonl``: one line per image; each object is repeated once per destination, with ``dest_box``
  set, the same ``bbox`` and the kept sentences as ``instructions``, plus an extra key the reader ignores:
  ``"generated": {"model", "checkpoint", "checkpoint_sha256", "decoding", "source_object", "dropped"}``;
- ``OUT/en.validation.jsonl``: a copy of the source test file; ``OUT/image_file``: a link to the source images;
  ``OUT/bins.json``: a copy when the source has one; ``OUT/augment.json``: the summary (counts, drops, speed).

It is resumable: lines are appended to ``OUT/en.train.jsonl.partial`` one image at a time (flushed and fsynced),
images already there are skipped on restart, and the finished file is moved into place with ``os.replace``.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import Tensor
from tqdm.auto import tqdm

from crt_core.data.bins import load_bin_layout
from crt_core.data.loading import load_scenes
from crt_core.data.records import DEST_CODES, BBox, Scene
from crt_core.decoding.rerank import Query
from crt_core.evaluation.destination import parse_destination
from crt_core.experiments.generate import PARTIAL_SUFFIX, Decoding, GenerateError, Generator, decode_batch
from crt_core.features import assemble_regions, load_or_build_features, stack_batch
from crt_core.features.cache import image_path_of
from crt_core.folders import claim_folder
from crt_core.paths import atomic_write_text, display_path, sha256_file


def source_bins(scene: Scene, object_index: int, bins: dict[str, BBox]) -> set[str]:
    """The bin(s) an object lies in: the synthetic metadata's ``bin`` when present, else every bin whose box
    contains the object's centre (empty when none does: then all four destinations are possible)."""
    obj = scene.objects[object_index]
    meta = obj.extra.get("synthetic")
    if isinstance(meta, dict) and meta.get("bin") in DEST_CODES:
        return {meta["bin"]}
    cx, cy = obj.bbox.center
    return {c for c, b in bins.items() if b.x <= cx < b.x + b.width and b.y <= cy < b.y + b.height}


def possible_destinations(scene: Scene, object_index: int, bins: dict[str, BBox]) -> list[str]:
    """Every bin but the one(s) the object lies in, in ``DEST_CODES`` order."""
    here = source_bins(scene, object_index, bins)
    return [c for c in DEST_CODES if c not in here]


def query_batch(store: Any, image_file: str, object_index: int, dest: str) -> tuple[Tensor, Tensor, Tensor]:
    """One query's regions (feats (R, D), boxes (R, 4), roles (R,)) for *any* destination (the store's
    ``sample_regions`` uses the annotated one)."""
    f = store.images[image_file]
    d = DEST_CODES.index(dest)
    ctx_feats, ctx_boxes = store.context_regions(image_file, object_index)
    return assemble_regions(f.object_feats[object_index], f.object_boxes[object_index], f.bin_feats[d],
                            f.bin_boxes[d], ctx_feats, ctx_boxes, store.num_regions)


def filter_sentences(sentences: Sequence[str], dest: str) -> tuple[list[str], int, int]:
    """Dedupe (keeping order) and drop sentences whose parsed destination is not ``dest`` →
    (kept, duplicates, dropped for the destination)."""
    kept, seen, dup, bad = [], set(), 0, 0
    for s in sentences:
        norm = " ".join(s.split())
        if not norm or norm in seen:
            dup += 1
            continue
        seen.add(norm)
        if parse_destination(norm) != dest:
            bad += 1
            continue
        kept.append(norm)
    return kept, dup, bad


def _done_images(partial: Path) -> set[str]:
    """Image files already written to a partial export; a torn last line (a crash mid-write) is cut off."""
    if not partial.is_file():
        return set()
    done, good_bytes = set(), 0
    with open(partial, "rb") as f:
        for raw in f:
            try:
                done.add(json.loads(raw.decode("utf-8"))["image_file"])
            except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
                break
            good_bytes += len(raw)
    if good_bytes != partial.stat().st_size:
        with open(partial, "r+b") as f:
            f.truncate(good_bytes)
    return done


def _check_same_export(out_dir: Path, partial: Path, meta: dict[str, Any]) -> None:
    """A partial export may only be resumed with the checkpoint and decoding that began it."""
    if not partial.is_file():
        return
    with open(partial, encoding="utf-8") as f:
        for n, raw in enumerate(f, 1):
            try:
                objects = json.loads(raw).get("objects") or []
            except (json.JSONDecodeError, AttributeError):
                return
            for obj in objects:
                g = obj.get("generated", {}) if isinstance(obj, dict) else {}
                if (g.get("checkpoint_sha256"), g.get("decoding")) != (meta["checkpoint_sha256"], meta["decoding"]):
                    raise GenerateError(f"{partial}: line {n}: field 'generated': begun with another checkpoint "
                                        f"or decoding; use another --out or delete {partial}")
                return


def copy_verified(src: Path, dst: Path) -> None:
    """``dst`` becomes a complete copy of ``src``: copied to a temporary name, fsync'ed, then renamed (a kill or a
    full disk leaves no truncated ``dst``); an existing ``dst`` whose bytes differ (a truncated copy left by an
    older version) is replaced."""
    if dst.is_file() and dst.stat().st_size == src.stat().st_size and sha256_file(dst) == sha256_file(src):
        return
    tmp = dst.with_name(f".{dst.name}.partial")
    try:
        with open(src, "rb") as fin, open(tmp, "wb") as fout:
            shutil.copyfileobj(fin, fout, 1 << 20)
            fout.flush()
            os.fsync(fout.fileno())
        shutil.copystat(src, tmp)
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _link_or_copy(src: Path, dst: Path) -> None:
    if dst.exists() or dst.is_symlink():
        return
    try:
        os.symlink(src.resolve(), dst, target_is_directory=src.is_dir())
    except OSError:
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, dst)


def _check_source(split: str, data_dir: str | Path, out_dir: str | Path) -> tuple[Path, Path]:
    """``split`` is train or validation and ``data_dir`` holds its file → (data_dir, out_dir) as paths."""
    if split not in ("train", "validation"):
        raise GenerateError(f"--split: {split!r} is not one of train|validation")
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    src_file = data_dir / f"en.{split}.jsonl"
    if not src_file.is_file():
        raise GenerateError(f"--data: {src_file} not found (a PFN-PIC-format folder has en.train.jsonl, "
                            f"en.validation.jsonl and image_file/)")
    return data_dir, out_dir


def _older_export(folder: Path) -> bool:
    """A folder an earlier version of this command wrote (before folder markers): its summary or partial file."""
    return (folder / "augment.json").is_file() or any(folder.glob("en.*.jsonl" + PARTIAL_SUFFIX))


def _source_scenes(gen: Generator, data_dir: Path, split: str, progress: bool, only_images: set[str] | None,
                   max_images: int | None) -> tuple[list[Scene], Any]:
    """The split's scenes to augment (``only_images``, then the first ``max_images``) and the feature store of
    both splits."""
    scenes = load_scenes(data_dir, split)
    other = load_scenes(data_dir, "validation" if split == "train" else "train")
    store = load_or_build_features(scenes + other, data_dir, gen.profile.features, gen.profile.data,
                                   device=str(gen.device), with_grid=True,
                                   progress=progress)
    if only_images is not None:
        scenes = [s for s in scenes if s.image_file in only_images]
    if max_images is not None:
        scenes = scenes[:max_images]
    return scenes, store


def _finished_export(out_dir: Path, final: Path, partial: Path, gen: Generator,
                     decoding: Decoding) -> dict[str, Any] | None:
    """The summary of a finished export in ``out_dir`` (refused when from another checkpoint or decoding); None
    when there is none."""
    if final.is_file() and not partial.is_file() and (out_dir / "augment.json").is_file():
        previous = json.loads((out_dir / "augment.json").read_text(encoding="utf-8"))
        if (previous.get("checkpoint_sha256"), previous.get("decoding")) != (gen.checkpoint_sha256,
                                                                              decoding.record()):
            raise GenerateError(f"{out_dir / 'augment.json'}: field 'checkpoint_sha256'/'decoding': {out_dir} "
                                f"holds an export from another checkpoint or decoding; use another --out")
        return previous
    return None


@dataclass
class _Export:
    """What every image of one export shares: generator, features, source folder, decoding and the counts."""

    gen: Generator
    store: Any
    data_dir: Path
    decoding: Decoding
    batch_size: int
    meta: dict[str, Any]          # the ``generated`` key's model, checkpoint and decoding
    totals: dict[str, int] = field(default_factory=lambda: {
        "queries": 0, "generated": 0, "kept": 0, "duplicates": 0, "dropped_destination": 0, "empty_queries": 0})

    def image_line(self, scene: Scene, k: int) -> dict[str, Any]:
        """The output line of the ``k``-th image: its objects, once per possible destination, with the kept
        sentences (the counts are added to ``totals``)."""
        w, h = self.store.images[scene.image_file].width, self.store.images[scene.image_file].height
        bins = load_bin_layout(self.data_dir, w, h)
        queries = [(i, d) for i in range(len(scene.objects)) for d in possible_destinations(scene, i, bins)]
        rng = torch.Generator(device=self.gen.device).manual_seed(self.decoding.seed * 1_000_003 + k)
        sentences = self._decode(scene, queries, rng)
        line: dict[str, Any] = {"image_file": scene.image_file}
        if scene.pcd_file is not None:
            line["pcd_file"] = scene.pcd_file
        line["objects"] = self._objects(scene, queries, sentences)
        return line

    def _decode(self, scene: Scene, queries: list[tuple[int, str]], rng: torch.Generator) -> list[list[str]]:
        """Sentences for each (object, destination) query of one image, ``batch_size`` queries at a time."""
        sentences: list[list[str]] = []
        for start in range(0, len(queries), self.batch_size):
            chunk = queries[start: start + self.batch_size]
            rows = [query_batch(self.store, scene.image_file, i, d) for i, d in chunk]
            grids = [self.store.images[scene.image_file].grid] * len(rows) if self.gen.needs_grid else None
            batch = stack_batch(rows, grids)
            if self.gen.profile.model.crt.source_bin:      # the bin holding each target, as crt generate gives it
                batch = self.store.with_source_bins(batch, [(scene.image_file, i) for i, _ in chunk])
            sentences += decode_batch(self.gen, batch, self.decoding, generator=rng,
                                      scenes=self.store, queries=[Query(scene.image_file, i, d) for i, d in chunk])
        return sentences

    def _objects(self, scene: Scene, queries: list[tuple[int, str]],
                 sentences: list[list[str]]) -> list[dict[str, Any]]:
        """The output objects of the queries that kept a sentence; every query is counted in ``totals``."""
        objects = []
        for (i, d), sents in zip(queries, sentences):
            kept, dup, bad = filter_sentences(sents, d)
            self.totals["queries"] += 1
            self.totals["generated"] += len(sents)
            self.totals["kept"] += len(kept)
            self.totals["duplicates"] += dup
            self.totals["dropped_destination"] += bad
            if not kept:
                self.totals["empty_queries"] += 1
                continue
            src = scene.objects[i]
            objects.append({"dest_box": d, "bbox": src.bbox.to_json(), "instructions": kept,
                            "generated": {**self.meta, "source_object": i,
                                          "dropped_destination": bad, "duplicates": dup}})
        return objects


def _write_lines(export: _Export, scenes: list[Scene], done: set[str], partial: Path, progress: bool) -> int:
    """Append the line of every image not yet ``done`` to ``partial`` (flushed and fsynced each) → lines written."""
    n_new = 0
    with open(partial, "a", encoding="utf-8") as f, \
            tqdm(total=len(scenes), initial=len(done), desc="augment", unit="image", disable=not progress) as bar:
        for k, scene in enumerate(scenes):
            if scene.image_file in done:
                continue
            f.write(json.dumps(export.image_line(scene, k), ensure_ascii=False) + "\n")
            f.flush()
            os.fsync(f.fileno())
            n_new += 1
            bar.update(1)
    return n_new


def _complete_folder(data_dir: Path, out_dir: Path, split: str, scenes: list[Scene]) -> None:
    """The rest of the dataset folder: the other split copied, the images linked, ``bins.json`` copied."""
    other_name = f"en.{'validation' if split == 'train' else 'train'}.jsonl"
    copy_verified(data_dir / other_name, out_dir / other_name)
    img_src = image_path_of(scenes[0], data_dir).parent if scenes else data_dir / "image_file"
    _link_or_copy(img_src, out_dir / "image_file")
    if (data_dir / "bins.json").is_file():
        copy_verified(data_dir / "bins.json", out_dir / "bins.json")


def _summary(export: _Export, out_dir: Path, split: str, scenes: list[Scene], n_new: int, resumed: int,
             seconds: float) -> dict[str, Any]:
    """What ``augment.json`` records (and :func:`augment_dataset` returns)."""
    totals = export.totals
    return {"source": display_path(export.data_dir), "split": split, "out": display_path(out_dir),
            "images": len(scenes), "images_this_process": n_new, "resumed_images": resumed, **totals,
            "dropped_share": totals["dropped_destination"] / max(totals["generated"], 1),
            "sentences_per_second_this_process": (round(totals["generated"] / seconds, 2)
                                                  if seconds > 0 and totals["generated"] else None),
            **export.meta,
            "note": "counts cover the images generated by this process; resumed images were written before"}


def augment_dataset(gen: Generator, data_dir: str | Path, out_dir: str | Path, num: int = 5,
                    decoding: Decoding | None = None, split: str = "train", batch_size: int = 32,
                    progress: bool = True, max_images: int | None = None,
                    only_images: set[str] | None = None) -> dict[str, Any]:
    """Write the augmented dataset folder (see the module docstring) and return its summary.

    ``decoding`` defaults to nucleus sampling (top-p 0.9) with ``num`` samples per query; greedy and beam give
    one sentence each. The sampling RNG is seeded per image (``decoding.seed`` and the image's position), so a
    resumed export draws what an uninterrupted one would. ``only_images`` keeps just those image files (e.g. the
    train split, not valid) and ``max_images`` the first N of them.
    """
    data_dir, out_dir = _check_source(split, data_dir, out_dir)
    claim_folder(out_dir, "augmented dataset", "--out", inputs=[("--data", data_dir)], legacy=_older_export)
    decoding = decoding or Decoding(method="sample", num=num, max_len=gen.profile.decode.max_len)
    if decoding.method == "sample":
        decoding.num = num
    scenes, store = _source_scenes(gen, data_dir, split, progress, only_images, max_images)
    final = out_dir / f"en.{split}.jsonl"
    partial = out_dir / (final.name + PARTIAL_SUFFIX)
    previous = _finished_export(out_dir, final, partial, gen, decoding)
    if previous is not None:
        return previous
    generated_meta = {"model": gen.method, "checkpoint": display_path(gen.checkpoint),
                      "checkpoint_sha256": gen.checkpoint_sha256, "decoding": decoding.record()}
    _check_same_export(out_dir, partial, generated_meta)
    done = _done_images(partial)
    export = _Export(gen, store, data_dir, decoding, batch_size, generated_meta)
    t0 = time.perf_counter()
    n_new = _write_lines(export, scenes, done, partial, progress)
    seconds = time.perf_counter() - t0
    os.replace(partial, final)
    _complete_folder(data_dir, out_dir, split, scenes)
    summary = _summary(export, out_dir, split, scenes, n_new, len(done), seconds)
    atomic_write_text(out_dir / "augment.json", json.dumps(summary, indent=1, sort_keys=True))
    return summary

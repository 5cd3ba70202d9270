"""Put a trained model to work: instructions for any image (``crt generate``); the dataset augmentation that is
the paper's stated purpose (``crt augment``) builds on it in :mod:`crt_core.experiments.augment`.

**Single image** (:func:`generate_for_image`). Inputs are the paper's x = (x_targ, x_dest, X_cont):

- x_targ: the user's target box ``x,y,w,h`` in pixels (PFN-PIC's convention, top-left corner plus size);
- x_dest: the bin quadrant ``tl|tr|bl|br`` of the image (``data.bins.quadrant_bins``), or the dataset's
  ``bins.json`` when the image belongs to a PFN-PIC-format dataset that has one;
- X_cont: ``--context`` boxes from a JSON file, else, when the image is found (by file name) in the checkpoint's
  dataset or in ``--data``, the context the run was trained with (``data.context``: the image's simulated
  detections by default, or its *other annotated objects*), else none. In the default ``"detector"`` mode the
  target box joins the given boxes and they are ordered top-to-bottom, left-to-right, as in training
  (``features.regions.query_context``). The result says which (``context_source``, ``context_mode``).

**Vocabulary check.** A checkpoint stores its config and a data fingerprint (the sha256 of the training samples
and the vocabulary's tokens, :func:`crt_core.training.run_config.data_fingerprint`) but not the vocabulary
itself. We rebuild the vocabulary from the checkpoint's ``data_root`` (or ``--data``) with the run's split
settings and refuse the checkpoint when the size or the fingerprint differs: decoding with another vocabulary would
print fluent nonsense. An exported model folder (``crt export-model``, :mod:`crt_core.experiments.model_folder`)
ships ``vocab.json`` beside the checkpoint, checked against it, so it needs no dataset.

**Augmentation** (``crt augment``) is in :mod:`crt_core.experiments.augment`.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Sequence

import torch

from crt_core.config import DecodeConfig, Profile
from crt_core.data.bins import load_bin_layout, quadrant_bins
from crt_core.data.pfnpic import read_jsonl
from crt_core.data.records import DEST_CODES, BBox, Scene
from crt_core.data.splits import build_splits, samples_of
from crt_core.data.vocab import Vocabulary
from crt_core.decoding.plan import beam_decode
from crt_core.decoding.rerank import Query, rerank_decode
from crt_core.decoding.search import greedy_decode, sample_decode
from crt_core.errors import UserError, checked_file
from crt_core.evaluation.identification import plan_label
from crt_core.experiments.model_folder import ExportError, checkpoint_file, shipped_vocabulary
from crt_core.features import features_for_query, load_backbone, load_image
from crt_core.features.cache import extract_image_features
from crt_core.features.detector import simulate_detections
from crt_core.features.regions import query_context, same_box
from crt_core.models.base import ROLE_CONTEXT, CaptionModel, FeatureBatch
from crt_core.paths import resolve, sha256_file
from crt_core.training import data_fingerprint, load_run_model, max_train_samples, subset_samples
from crt_core.training.checkpoint import CheckpointError
from crt_core.training.listener import load_rerank_listener

DECODING_METHODS = ("greedy", "beam", "sample")
PARTIAL_SUFFIX = ".partial"


class GenerateError(UserError):
    """Bad input to ``crt generate`` / ``crt augment``: the message names the file and field."""


@dataclass
class Decoding(DecodeConfig):
    """How sentences are decoded: greedy, beam search or nucleus sampling (``top_p``, ``num``). The search fields
    (``beam_size``, ``max_len``, ``length_penalty``, ``plan_widen_to``) are the run's :class:`DecodeConfig`'s,
    keyword-only; ``method`` comes first."""

    method: str = "greedy"
    top_p: float = 0.9
    num: int = 1
    seed: int = 0
    rerank: Any = None     # a decoding.rerank.RerankConfig: listener-reranked candidates instead of ``method``'s output

    def __post_init__(self) -> None:
        if self.method not in DECODING_METHODS:
            raise GenerateError(f"decoding: method {self.method!r} is not one of {DECODING_METHODS}")
        for option, value in (("--beam", self.beam_size), ("--num", self.num), ("--max-len", self.max_len)):
            if value < 1:
                raise GenerateError(f"{option} {value}: must be >= 1")
        if not 0.0 < self.top_p <= 1.0:
            raise GenerateError(f"--top-p {self.top_p}: must be in (0, 1]")

    def record(self) -> dict[str, Any]:
        """The settings that matter for this method (what the ``generated`` key stores)."""
        keep = {"greedy": ("method", "max_len"), "beam": ("method", "beam_size", "max_len", "length_penalty", "plan_widen_to"),
                "sample": ("method", "top_p", "num", "max_len", "seed")}[self.method]
        out = {k: getattr(self, k) for k in keep}
        if self.rerank is not None:
            out["rerank"] = self.rerank.record()
        return out

    def rerank_config(self) -> Any:
        """``rerank`` with this decoding's ``max_len`` (the one length both searches use)."""
        return dataclasses.replace(self.rerank, max_len=self.max_len)


# ----------------------------------------------------------------------------------------------- the generator

@dataclass
class Generator:
    """A checkpoint ready to decode: model, run profile, vocabulary, backbone and where they came from."""

    model: CaptionModel
    profile: Profile
    vocab: Vocabulary
    backbone: Any
    checkpoint: Path
    checkpoint_sha256: str
    data_dir: Path
    device: torch.device
    method: str = field(init=False)
    rerank_listeners: dict[str, Any] = field(default_factory=dict, init=False)   # path → (listener, meta)

    def __post_init__(self) -> None:
        self.method = self.profile.model.method

    def rerank_listener(self, path: str | None) -> Any:
        """The reranking listener at ``path`` (loaded once; refused when trained with another vocabulary)."""
        if not path:
            raise GenerateError("--rerank: the reranking listener's checkpoint path is required")
        if path not in self.rerank_listeners:
            # relative to the working directory, else to the project root (what committed records hold)
            found = Path(path) if Path(path).is_file() else resolve(path)
            if not found.is_file():
                raise GenerateError(f"--rerank: {path}: listener checkpoint not found")
            try:
                self.rerank_listeners[path] = load_rerank_listener(found, self.vocab)
            except (CheckpointError, KeyError, TypeError) as err:
                raise GenerateError(f"--rerank: {path}: not a usable listener ({err})") from None
        return self.rerank_listeners[path][0]

    @property
    def needs_grid(self) -> bool:
        return self.model.needs_grid


def vocabulary_for(profile: Profile, ckpt: dict[str, Any], ckpt_path: Path, data_dir: Path) -> Vocabulary:
    """The run's vocabulary rebuilt from ``data_dir``, checked against the checkpoint (size and fingerprint)."""
    if not (data_dir / "en.train.jsonl").is_file():
        raise GenerateError(f"{ckpt_path}: field 'config.data.data_root': the training data {data_dir} is not "
                            f"there (needed for the vocabulary); pass --data DIR with the dataset it was trained on")
    splits = build_splits(data_dir, profile.data)
    vocab = splits.vocab
    if len(vocab) != profile.model.vocab_size:
        raise GenerateError(f"{ckpt_path}: field 'config.model.vocab_size': the checkpoint has a vocabulary of "
                            f"{profile.model.vocab_size} tokens but {data_dir} gives {len(vocab)}: a checkpoint "
                            f"from another vocabulary or dataset")
    saved = (ckpt.get("run_config") or {}).get("data_fingerprint")
    if saved is not None:
        method = profile.model.method
        seed = int((ckpt.get("run_config") or {}).get("seed", 0))
        samples = subset_samples(samples_of(splits.train), max_train_samples(profile.train, method), seed)
        here = data_fingerprint(samples, vocab)
        if here != saved:
            raise GenerateError(f"{ckpt_path}: field 'run_config.data_fingerprint': {saved} does not match {here} "
                                f"rebuilt from {data_dir} (another vocabulary or training split)")
    return vocab


def load_generator(checkpoint: str | Path, data_dir: str | Path | None = None, device: str = "cpu") -> Generator:
    """Load ``checkpoint`` (:func:`checkpoint_file`: a checkpoint, an exported model folder or a run folder) with
    its vocabulary and backbone; every mismatch raises :class:`GenerateError` naming the file and field."""

    try:
        path = checkpoint_file(checkpoint)
    except ExportError as err:
        raise GenerateError(str(err)) from None
    try:
        model, profile, ckpt = load_run_model(path, device=device)
    except (CheckpointError, KeyError, TypeError) as err:
        raise GenerateError(f"{path}: not a usable checkpoint ({err})") from None
    root = resolve(profile.data.data_root)
    if data_dir is not None and not (root / "en.train.jsonl").is_file():
        root = Path(data_dir)

    try:    # an exported model folder (crt_core.experiments.export) ships its vocabulary: no dataset needed
        vocab = shipped_vocabulary(path, profile.model.vocab_size)
    except ExportError as err:
        raise GenerateError(str(err)) from None
    if vocab is None:
        vocab = vocabulary_for(profile, ckpt, path, root)
    try:
        backbone = load_backbone(profile.features, device=device)
    except Exception as err:  # noqa: BLE001 - any weights problem is reported as bad input
        raise GenerateError(f"{path}: field 'config.features': cannot load the backbone ({err})") from None
    if backbone.feat_dim != profile.model.feat_dim:
        raise GenerateError(f"{path}: field 'config.model.feat_dim': the model expects {profile.model.feat_dim}-d "
                            f"features but backbone {profile.features.backbone!r} gives {backbone.feat_dim}")
    return Generator(model=model, profile=profile, vocab=vocab, backbone=backbone, checkpoint=path,
                     checkpoint_sha256=sha256_file(path), data_dir=root, device=torch.device(device))


# ----------------------------------------------------------------------------------------------- decoding

def decode_batch(gen: Generator, batch: FeatureBatch, decoding: Decoding,
                 generator: torch.Generator | None = None, queries: Sequence[Any] | None = None,
                 scenes: Any = None) -> list[list[str]]:
    """A batch of B queries → B lists of sentences (1 for greedy/beam, ``num`` for sampling; with
    ``decoding.rerank`` the best 1 (``num`` for sampling) by the reranking score, which needs the
    ``decoding.rerank.Query`` of each row and the ``scenes`` (a FeatureStore) the listener reads)."""
    batch = batch.to(gen.device)
    if decoding.rerank is not None:
        if queries is None or scenes is None:
            raise GenerateError("decoding: reranking needs each query's target, destination and scene")
        cfg = decoding.rerank_config()
        top_n = decoding.num if decoding.method == "sample" else 1
        return [e["sentences"] for e in rerank_decode(gen.model, batch, queries, scenes, gen.vocab,
                                                      gen.rerank_listener(cfg.rerank_listener), cfg,
                                                      generator=generator, top_n=top_n, plan_label=plan_label)]
    if decoding.method == "greedy":
        tokens = greedy_decode(gen.model, batch, max_len=decoding.max_len)[:, None]             # (B, 1, T)
    elif decoding.method == "beam":
        # min_len=1: an instruction has at least one word; without it a wide beam keeps the empty hypothesis
        # (EOS first, one cheap log-probability) and prints an empty sentence. A spatial-plan model gets the beam
        # that agrees with its plan (crt_core.decoding.plan).
        tokens = beam_decode(gen.model, batch, gen.vocab, decoding.beam_size, decoding.max_len,
                             decoding.length_penalty, min_len=1, widen_to=decoding.plan_widen_to,
                             plan_label=plan_label)[:, None]                                     # (B, 1, T)
    else:
        tokens = sample_decode(gen.model, batch, max_len=decoding.max_len, top_p=decoding.top_p,
                               num=decoding.num, generator=generator)                          # (B, num, T)
    return [[gen.vocab.decode(row) for row in rows] for rows in tokens.cpu().tolist()]


def attention_summary(gen: Generator, batch: FeatureBatch, max_len: int, region_labels: Sequence[str]
                      ) -> dict[str, Any] | None:
    """Greedy decode with the decoder's cross-attention (CRT/ORT): per generated word, the attention over the
    regions averaged over layers and heads (of the *greedy* sentence, which it names; beam/sampled sentences may
    differ). None for a model that exposes none."""
    try:
        tokens, att = greedy_decode(gen.model, batch.to(gen.device), max_len=max_len, return_attention=True)
    except (NotImplementedError, KeyError, RuntimeError):
        return None
    words = [gen.vocab.itos[t] for t in tokens[0].tolist() if t not in (0,)]
    if att.ndim != 5:     # (B, T, L, H, R) for the Transformers; anything else is not summarised
        return None
    per_word = att[0].float().mean(dim=(1, 2))                                    # (T, R)
    n = len(region_labels)
    return {"sentence": gen.vocab.decode(tokens[0].tolist()), "decoding": "greedy", "tokens": words,
            "regions": list(region_labels),
            "weights": [[round(float(v), 5) for v in row[:n]] for row in per_word[: len(words)]]}


# ----------------------------------------------------------------------------------------------- inputs

def parse_box(text: str, field_name: str = "--target") -> BBox:
    """``"x,y,w,h"`` (pixels) → BBox; a clear error for anything else."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        x, y, w, h = (float(p) for p in parts)
    except ValueError:
        raise GenerateError(f"{field_name}: expected x,y,w,h in pixels (4 numbers), got {text!r}") from None
    box = BBox(x, y, w, h)
    if not all(v == v and abs(v) != float("inf") for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise GenerateError(f"{field_name}: {text!r} needs a finite, positive width and height")
    return box


def check_box_in_image(box: BBox, width: int, height: int, where: str) -> None:
    """A box must lie wholly inside the image (a user box partly outside is a mistake, not a crop)."""
    x0, y0, x1, y1 = box.xyxy
    if x0 < 0 or y0 < 0 or x1 > width or y1 > height:
        raise GenerateError(f"{where}: box {list(box.to_json().values())} (x,y,w,h) is not inside the "
                            f"{width}x{height} image")


def load_context_boxes(path: str | Path) -> list[BBox]:
    """A JSON file of context boxes: a list of ``{"x","y","width","height"}`` objects or ``[x, y, w, h]`` lists
    (or ``{"boxes": [...]}``)."""
    p = checked_file(path, "--context file")
    try:
        spec = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GenerateError(f"{p}: line {getattr(err, 'lineno', 1)}: not valid JSON ({err})") from None
    except RecursionError:
        raise GenerateError(f"{p}: --context file: JSON nested too deep (expected a list of boxes)") from None
    if isinstance(spec, dict):
        spec = spec.get("boxes")
    if not isinstance(spec, list):
        raise GenerateError(f"{p}: line 1: field 'boxes': expected a list of boxes")
    boxes = []
    for i, item in enumerate(spec):
        try:
            if isinstance(item, dict):
                vals = [float(item[k]) for k in ("x", "y", "width", "height")]
            else:
                vals = [float(v) for v in item]
                if len(vals) != 4:
                    raise ValueError("needs 4 numbers")
        except (KeyError, TypeError, ValueError) as err:
            raise GenerateError(f"{p}: line 1: field 'boxes[{i}]': expected x, y, width, height ({err})") from None
        boxes.append(parse_box(",".join(map(str, vals)), f"{p}: field 'boxes[{i}]'"))
    return boxes


def find_scene(image_path: str | Path, data_dirs: Sequence[Path]) -> tuple[Scene, Path] | None:
    """The annotated scene of ``image_path`` (matched by file name) in the first dataset that has it."""
    name = Path(image_path).name
    for d in data_dirs:
        for split in ("train", "validation"):
            path = d / f"en.{split}.jsonl"
            if not path.is_file():
                continue
            for scene in read_jsonl(path):
                if scene.image_file == name:
                    return scene, d
    return None


def _query_context(gen: Generator, found: tuple[Scene, Path] | None, context: Sequence[BBox] | None,
                   target: BBox, w: int, h: int) -> tuple[list[BBox], bool, str]:
    """The query's context boxes (see :func:`generate_for_image`) → (boxes, whether they already include the
    target, where they came from)."""
    detector = gen.profile.data.context == "detector"
    includes_target = False
    if context is not None:
        for i, b in enumerate(context):
            check_box_in_image(b, w, h, f"--context box {i}")
        ctx = list(context)
        includes_target = not ctx                     # --no-context: no context regions at all
        context_source = f"--context ({len(ctx)} boxes)" if ctx else "--no-context"
    elif found is not None and detector:
        scene, where = found
        ctx = simulate_detections(scene.image_file, [o.bbox for o in scene.objects], w, h, gen.profile.data).boxes
        includes_target = any(same_box(o.bbox, target) for o in scene.objects)   # else the target joins them
        context_source = (f"the {len(ctx)} simulated detections of the {len(scene.objects)} annotated objects of "
                          f"{scene.image_file} in {where}")
    elif found is not None:
        scene, where = found
        ctx = [o.bbox.clipped(w, h) for o in scene.objects if not same_box(o.bbox, target)]
        context_source = (f"the {len(ctx)} other annotated objects of {scene.image_file} in {where}")
    else:
        ctx = []
        context_source = "the image is not in a PFN-PIC-format dataset and no --context was given"
    return ctx, includes_target, context_source


def describe_context(origin: str, target: BBox, regions: Sequence[BBox]) -> str:
    """What ``crt generate`` says about the context regions the model actually read: their number first (the
    same count as the result's ``n_context``), whether the target box is among them (detector-style context
    holds the target, so a query with no boxes still has that one region), then where the boxes came from."""
    n = len(regions)
    if n == 0:
        return f"none ({origin})"
    joined = any(same_box(b, target) for b in regions)
    what = ("the target box alone" if joined and n == 1 else
            f"{n} regions, the target box among them" if joined else f"{n} region{'s' if n > 1 else ''}")
    return f"{what} ({origin})"


def _query_bins(found: tuple[Scene, Path] | None, w: int, h: int) -> tuple[dict[str, BBox], str]:
    """The bins of the image (its dataset's ``bins.json``, else its quadrants) → (bins, where they came from)."""
    if found is not None and (found[1] / "bins.json").is_file():
        return load_bin_layout(found[1], w, h), f"{found[1] / 'bins.json'}"
    return quadrant_bins(0.0, 0.0, float(w), float(h)), "the image's quadrants"


def _decode_query(gen: Generator, img: torch.Tensor, batch: FeatureBatch, target: BBox, ctx: list[BBox],
                  bins: dict[str, BBox], dest: str, decoding: Decoding) -> tuple[list[str], dict[str, Any] | None]:
    """One query's sentences (img (3, H, W), batch of 1) → (sentences, the rerank record or None)."""
    rng = torch.Generator(device=gen.device).manual_seed(decoding.seed)
    if decoding.rerank is None:
        return decode_batch(gen, batch, decoding, generator=rng)[0], None
    # the listener reads the whole scene: the target (object 0), the context objects, the four bins
    scene = extract_image_features(img, [target, *ctx], bins, gen.backbone, gen.profile.features,
                                   with_grid=False)
    cfg = decoding.rerank_config()
    entry = rerank_decode(gen.model, batch.to(gen.device), [Query("query", 0, dest)],
                          SimpleNamespace(images={"query": scene}), gen.vocab,
                          gen.rerank_listener(cfg.rerank_listener), cfg, generator=rng,
                          top_n=decoding.num if decoding.method == "sample" else 1, keep_candidates=True,
                          plan_label=plan_label)[0]
    rerank_info = {"listener": cfg.rerank_listener,
                   "listener_meta": gen.rerank_listeners[cfg.rerank_listener][1],
                   "candidates": entry["candidates"]}
    return entry["sentences"], rerank_info


def generate_for_image(gen: Generator, image: str | Path, target: BBox, dest: str,
                       context: Sequence[BBox] | None = None, decoding: Decoding | None = None,
                       data_dir: str | Path | None = None, with_attention: bool = False) -> dict[str, Any]:
    """Instruction(s) for one image, target box and destination bin.

    ``context=None`` takes the image's context as training did when the image is in a PFN-PIC-format dataset
    (``data_dir``, else the checkpoint's): with ``data.context = "detector"`` the image's simulated detections
    (the target among them); with ``"annotated_nearest"`` the other annotated objects (an annotated box within
    1 px of the target is the target itself and is left out, so a box that matches none makes every annotated
    object context). Else no context, or in detector mode the target box alone. ``context=[]`` forces none. Given
    boxes are ordered and capped by the checkpoint's rule (``features.regions.query_context``: in detector mode
    the target box joins them). Returns a dict with
    ``sentences``, ``context_source``, ``n_context``, ``bins_source``, ``decoding``, ``seconds`` and, with
    ``with_attention``, ``attention`` (CRT/ORT only).
    """
    decoding = decoding or Decoding(max_len=gen.profile.decode.max_len)
    if dest not in DEST_CODES:
        raise GenerateError(f"--dest: {dest!r} is not one of {'|'.join(DEST_CODES)}")
    try:
        img = load_image(image)                                                     # (3, H, W)
    except (FileNotFoundError, ValueError) as err:
        raise GenerateError(f"--image: {err}") from None
    _, h, w = img.shape
    check_box_in_image(target, w, h, f"--target ({image})")
    found = find_scene(image, ([Path(data_dir)] if data_dir is not None else []) + [gen.data_dir])
    ctx, includes_target, context_source = _query_context(gen, found, context, target, w, h)
    bins, bins_source = _query_bins(found, w, h)
    t0 = time.perf_counter()
    batch = features_for_query(img, target, dest, ctx, gen.backbone, gen.profile.features, gen.profile.data,
                               bins=bins, with_grid=gen.needs_grid, context_includes_target=includes_target,
                               with_source_bin=gen.model.needs_source_bin)
    n_context = int((batch.region_roles[0] == ROLE_CONTEXT).sum())
    regions = query_context(target, ctx, gen.profile.data, includes_target)    # what features_for_query read
    if len(regions) != n_context:
        raise AssertionError(f"context regions {len(regions)} != the batch's {n_context}")
    context_source = describe_context(context_source, target, regions)
    sentences, rerank_info = _decode_query(gen, img, batch, target, ctx, bins, dest, decoding)
    out: dict[str, Any] = {
        "image": str(image), "image_size": [w, h], "target": target.to_json(), "dest": dest,
        "sentences": sentences, "method": gen.method, "checkpoint": str(gen.checkpoint),
        "checkpoint_sha256": gen.checkpoint_sha256, "decoding": decoding.record(),
        "context_source": context_source, "n_context": n_context, "context_mode": gen.profile.data.context,
        "bins_source": bins_source, "seconds": round(time.perf_counter() - t0, 4),
    }
    if rerank_info is not None:
        out["rerank"] = rerank_info
    if with_attention:
        labels = ["target", f"destination ({dest})"] + [f"context {i}" for i in range(out["n_context"])]
        out["attention"] = attention_summary(gen, batch, decoding.max_len, labels)
    return out

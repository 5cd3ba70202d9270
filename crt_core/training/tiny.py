"""A seconds-sized in-memory training job, for tests (resume, DDP) and ``crt bench``.

``python -m crt_core.training.tiny --tiny-test RUN_DIR`` trains it in a subprocess (the kill-and-resume and the
``torchrun`` tests use that).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Mapping, Sequence

import torch
from torch import Tensor

from crt_core.config import DecodeConfig, Profile, get_profile
from crt_core.data.records import BBox, Sample, Scene, SceneObject
from crt_core.data.vocab import Vocabulary
from crt_core.evaluation.metrics import cider_d
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET, CaptionModel, FeatureBatch
from crt_core.training.feeder import RunData
from crt_core.training.loop import train_run
from crt_core.training.options import TrainOptions


class InMemoryFeatureStore:
    """A feature source over precomputed per-(image, object) tensors: feats (R, D), boxes (R, 4), roles (R,)."""

    def __init__(self, rows: Mapping[tuple[str, int], tuple[Tensor, Tensor, Tensor]]) -> None:
        if not rows:
            raise ValueError("InMemoryFeatureStore: no rows")
        self.rows = dict(rows)
        self.feat_dim = int(next(iter(self.rows.values()))[0].shape[-1])
        self.image_files = {image for image, _ in self.rows}

    def __contains__(self, image_file: str) -> bool:
        return image_file in self.image_files

    def batch(self, samples: Sequence[Sample]) -> FeatureBatch:
        try:
            rows = [self.rows[(s.image_file, s.object_index)] for s in samples]
        except KeyError as err:
            raise KeyError(f"InMemoryFeatureStore: no features for (image, object) {err}") from None
        feats = torch.stack([r[0] for r in rows])                                  # (B, R, D)
        boxes = torch.stack([r[1] for r in rows])                                  # (B, R, 4)
        roles = torch.stack([r[2] for r in rows])                                  # (B, R)
        return FeatureBatch(region_feats=feats, region_boxes=boxes, region_roles=roles,
                            target_feat=feats[:, 0].clone(), target_box=boxes[:, 0].clone())


_TINY_COLOURS = ("red", "blue", "green", "yellow")
_TINY_THINGS = ("can", "bottle", "box", "cup")
_TINY_BINS = {"tl": "top left", "tr": "top right", "bl": "bottom left", "br": "bottom right"}


def tiny_job(seed: int = 0, images: int = 8, objects: int = 4, feat_dim: int = 16) -> tuple[Profile, RunData]:
    """A seconds-sized job: scenes whose instructions ("move the red can to the top left box") are determined by
    the target's and destination's fake features, so a tiny CRT learns them within a few epochs."""
    g = torch.Generator().manual_seed(seed)
    codes = list(_TINY_BINS)
    n_regions = objects + 1
    scenes, rows = [], {}
    for i in range(images):
        image = f"{i + 1}.png"
        objs, feats, boxes = [], [], []
        for j in range(objects):
            colour = int(torch.randint(len(_TINY_COLOURS), (1,), generator=g))
            thing = int(torch.randint(len(_TINY_THINGS), (1,), generator=g))
            dest = codes[int(torch.randint(4, (1,), generator=g))]
            xy = torch.rand(2, generator=g) * 0.8
            box = torch.cat([xy, xy + 0.1 + 0.1 * torch.rand(2, generator=g)])
            f = 0.1 * torch.randn(feat_dim, generator=g)
            f[colour] += 1.0
            f[len(_TINY_COLOURS) + thing] += 1.0
            text = f"move the {_TINY_COLOURS[colour]} {_TINY_THINGS[thing]} to the {_TINY_BINS[dest]} box"
            objs.append(SceneObject(BBox(*(box[:2] * 100).tolist(), *((box[2:] - box[:2]) * 100).tolist()), dest,
                                    [text, text.replace("move", "put")]))
            feats.append(f)
            boxes.append(box)
        scenes.append(Scene(image_file=image, objects=objs, source="tiny_job", line=i + 1))
        for j, obj in enumerate(objs):
            dest_feat = torch.zeros(feat_dim)
            dest_feat[8 + codes.index(obj.dest_box)] = 1.0
            q = codes.index(obj.dest_box)
            dest_box = torch.tensor([0.5 * (q % 2), 0.5 * (q // 2), 0.5 * (q % 2) + 0.5, 0.5 * (q // 2) + 0.5])
            others = [k for k in range(objects) if k != j]
            region_feats = torch.stack([feats[j], dest_feat] + [feats[k] for k in others])    # (R, D)
            region_boxes = torch.stack([boxes[j], dest_box] + [boxes[k] for k in others])     # (R, 4)
            roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * len(others))
            rows[(image, j)] = (region_feats, region_boxes, roles)
    vocab = Vocabulary.build((t for s in scenes for o in s.objects for t in o.instructions), max_len=12)
    n_valid = max(1, images // 4)
    data = RunData(store=InMemoryFeatureStore(rows), vocab=vocab, train=scenes[n_valid:],
                   valid=scenes[:n_valid], test=scenes[:n_valid], provenance={"source": "tiny_job", "seed": seed})
    profile = get_profile("smoke")
    profile.name = "tiny"
    profile.model = dataclasses.replace(profile.model, feat_dim=feat_dim, d_model=16, n_heads=2, n_enc_layers=1,
                                        n_dec_layers=1, d_ff=32, dropout=0.1, max_regions=n_regions + 1)
    profile.train = dataclasses.replace(profile.train, lr=5e-3, batch_size=4, eval_every_samples=16, device="cpu",
                                        epochs={m: 3 for m in profile.train.epochs})
    profile.decode = DecodeConfig(beam_size=2, max_len=14)
    return profile, data


def tiny_score(candidates: Mapping[str, str], references: Mapping[str, list[str]]) -> dict[str, float]:
    """CIDEr-D ×100 on lower-cased whitespace tokens, in pure Python (no Java): for tests and the tiny job."""
    cand = {k: " ".join(v.lower().split()) for k, v in candidates.items()}
    refs = {k: [" ".join(r.lower().split()) for r in references[k]] for k in candidates}
    return {"CIDEr-D": 100.0 * cider_d(cand, refs)[0]}


class Crash(Exception):
    """Raised by :func:`crash_then_resume`'s step hook: a run killed in the middle of its training."""


def crash_then_resume(profile: Profile, data: RunData, run_dir: Path, options: TrainOptions,
                      crash_step: int) -> dict:
    """Train into ``run_dir`` until a crash right after step ``crash_step``, then run again with ``options``
    (which resumes from the last ``last.pt``); the resumed run's summary."""
    def hook(step: int, model: torch.nn.Module) -> None:
        if step == crash_step:
            raise Crash(f"step {step}")

    try:
        train_run(profile, "crt", None, 0, run_dir, data, options=dataclasses.replace(options, step_hook=hook))
    except Crash:
        return train_run(profile, "crt", None, 0, run_dir, data, options=options)
    raise AssertionError(f"crash_then_resume: the run ended before step {crash_step}")


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crt_core.training.tiny",
                                     description="Run the tiny in-memory training job (tests: resume, DDP).")
    parser.add_argument("--tiny-test", metavar="RUN_DIR", required=True, help="run directory of the tiny job")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint-every", type=int, default=2)
    parser.add_argument("--sleep-per-step", type=float, default=0.0, help="seconds to sleep after each step")
    parser.add_argument("--dump-weights", metavar="DIR", help="write DIR/rank<r>.pt with this rank's final weights")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    profile, data = tiny_job(seed=0)
    profile.train.epochs = {m: args.epochs for m in profile.train.epochs}
    final: dict[str, Tensor] = {}

    def hook(step: int, model: CaptionModel) -> None:
        if args.sleep_per_step > 0:
            time.sleep(args.sleep_per_step)
        if args.dump_weights:   # keep the latest weights of this rank (the last call holds the final ones)
            final.update({k: v.detach().clone() for k, v in model.state_dict().items()})

    summary = train_run(profile, "crt", None, args.seed, args.tiny_test, data,
                        options=TrainOptions(device="cpu", checkpoint_every=args.checkpoint_every, log_every=3,
                                             score_fn=tiny_score, progress=False, step_hook=hook))
    if args.dump_weights:
        rank = int(os.environ.get("RANK", "0"))
        Path(args.dump_weights).mkdir(parents=True, exist_ok=True)
        torch.save(final, Path(args.dump_weights) / f"rank{rank}.pt")
    print(json.dumps({k: summary[k] for k in ("steps", "best_value", "best_step", "selection_metric")}))
    return 0


if __name__ == "__main__":
    sys.exit(_main())

"""Bit-for-bit parity of CRT, ORT and every CRT add-on with golden values (tests/fixtures/crt_parity_golden.json).

The golden file was written by this module (``python tests/test_crt_parity.py --write``) before models/crt.py was
restructured; a change of structure must leave all of it unchanged. Per configuration, on one torch thread with
fixed seeds, on the CPU:

- the state_dict's parameter names, shapes and order (checkpoints and optimizer state depend on them) and a hash
  of the freshly initialised weights (the order the constructors draw from the generator);
- in eval mode: the teacher-forced logits (sha256 of their bytes and their exact sum), the auxiliary loss, the
  encoder memory and the plan logit, the captured encoder attention, greedy and beam-search token ids;
- in train mode with a seeded dropout: the logits, the auxiliary loss and every gradient.

The shipped model (models/default/model.pt, variant best: every add-on) must load with strict=True and give the
same greedy tokens and logits on a fixed batch.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest
import torch

from tests.conftest import cpu_signature, skip_unless_pinned_here
from crt_core.config import ModelConfig
from crt_core.decoding.search import beam_search, greedy_decode
from crt_core.experiments.variants import VARIANTS
from crt_core.model_config import with_model_fields
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.tokens import BOS_ID
from crt_core.training.evaluate import load_run_model

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "fixtures" / "crt_parity_golden.json"
SHIPPED = ROOT / "models" / "default" / "model.pt"
FEAT, VOCAB, MAX_LEN = 12, 24, 8

CONFIGS: dict[str, dict] = {          # ModelConfig fields by their paths (``crt.relations``), as the variants name them
    "faithful": {},
    "ort": {"method": "ort", "displacement_variant": "ort"},
    "context_only": {"streams": ("context",)},
    "no_destination": {"streams": ("target", "context")},
    "signed": {"displacement_variant": "signed"},
    "position": {"crt.position_in_crb": True},
    "relations_learned": {"crt.relations": "learned"},
    "relations_cosine": {"crt.relations": "cosine"},
    "plan_slot": {"crt.spatial_plan": True, "crt.plan_inputs": "slot"},
    "plan_slot_relations": {"crt.spatial_plan": True, "crt.plan_inputs": "slot", "crt.relations": "cosine"},
    "plan_score": {"crt.spatial_plan": True, "crt.plan_inputs": "score", "crt.relations": "learned"},
    "source_bin": {"crt.source_bin": True},
    "source_bin_position": {"crt.source_bin": True, "crt.position_in_crb": True},
    "best": dict(VARIANTS["best"].model_fields),
}


def _config(fields: dict) -> ModelConfig:
    base = ModelConfig(feat_dim=FEAT, d_model=32, n_heads=4, n_enc_layers=2, n_dec_layers=2, d_ff=48, dropout=0.1,
                       vocab_size=VOCAB)
    return with_model_fields(base, fields)


def _boxes(g: torch.Generator, b: int, r: int) -> torch.Tensor:
    xy = torch.rand(b, r, 2, generator=g) * 0.7
    return torch.cat([xy, xy + 0.05 + torch.rand(b, r, 2, generator=g) * 0.25], -1)


def make_batch(feat_dim: int = FEAT, b: int = 4, n_ctx: int = 4, seed: int = 0) -> FeatureBatch:
    """[targ, dest, cont * n_ctx, pad, pad]: sample i keeps n_ctx - i % 3 context regions (its own padding), the
    last slot is padding in every sample (drop_empty_slots removes it), context slot 0 is the target's own
    detection, context slot 1 a look-alike of the target."""
    g = torch.Generator().manual_seed(seed)
    r = 2 + n_ctx + 2
    feats = torch.randn(b, r, feat_dim, generator=g) * 2
    boxes = _boxes(g, b, r)
    roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * n_ctx + [ROLE_PAD] * 2).repeat(b, 1)
    for i in range(b):
        roles[i, 2 + n_ctx - i % 3: 2 + n_ctx] = ROLE_PAD
    boxes[:, 2] = boxes[:, 0] + 0.01                                     # own detection (IoU > 0.5)
    feats[:, 2] = feats[:, 0] + 0.1 * torch.randn(b, feat_dim, generator=g)
    feats[:, 3] = feats[:, 0] + 0.5 * torch.randn(b, feat_dim, generator=g)   # look-alike
    pad = roles == ROLE_PAD
    feats[pad] = 0.0
    boxes[pad] = 0.0
    kinds = torch.randint(-1, 3, (b, r), generator=g)
    kinds[pad] = -1
    return FeatureBatch(feats, boxes, roles, region_kinds=kinds,
                        source_bin_feat=torch.randn(b, feat_dim, generator=g), source_bin_box=_boxes(g, b, 1)[:, 0])


def make_tokens(b: int = 4, t: int = 6, seed: int = 1, vocab: int = VOCAB) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    tok = torch.randint(4, vocab, (b, t), generator=g)
    tok[:, 0] = BOS_ID
    return tok


def _hash(*tensors) -> str:
    h = hashlib.sha256()
    for t in tensors:
        if t is None:
            h.update(b"none")
            continue
        t = t.detach().contiguous().cpu()
        h.update(str((t.dtype, tuple(t.shape))).encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.view(torch.int16).numpy().tobytes())
    return h.hexdigest()


def _sum(t: torch.Tensor) -> str:
    return float(t.detach().double().sum()).hex()


def _with_plan_labels(batch: FeatureBatch) -> FeatureBatch:
    return FeatureBatch(**{**batch.__dict__, "plan_labels": torch.tensor([1, 0, 0, 1])})


def record(model: torch.nn.Module, batch: FeatureBatch, tokens: torch.Tensor, max_len: int) -> dict:
    """Everything the golden file pins for one model."""
    sd = model.state_dict()
    out = {"state_dict": [[k, list(v.shape)] for k, v in sd.items()],
           "parameters": [n for n, _ in model.named_parameters()]}
    model.eval()
    with torch.no_grad():
        fwd = model(_with_plan_labels(batch), tokens)
        out["eval_logits"] = [_hash(fwd.logits), _sum(fwd.logits)]
        out["eval_aux"] = float(fwd.aux_loss).hex()
        state = model.encode(batch)
        out["memory"] = [_hash(state["memory"], state["memory_mask"]), _sum(state["memory"])]
        out["plan"] = [_hash(state.get("plan_logit"), state.get("plan")),
                       None if state.get("plan") is None else state["plan"].tolist()]
        cap = model.encode(batch, capture_attention=True)
        out["attention"] = _hash(*[t for layer in cap["encoder_attention"] for t in (layer["weights"], layer["geo"])])
    greedy, attention = greedy_decode(model, batch, max_len=max_len, return_attention=True)
    out["greedy"] = greedy.tolist()
    out["greedy_attention"] = _hash(attention)
    out["beam"] = beam_search(model, batch, beam_size=3, max_len=max_len).tolist()
    model.train()
    torch.manual_seed(123)
    fwd = model(_with_plan_labels(batch), tokens)
    (fwd.logits.square().mean() + fwd.aux_loss).backward()
    out["train_logits"] = [_hash(fwd.logits), _sum(fwd.logits)]
    out["train_aux"] = float(fwd.aux_loss.detach()).hex()
    out["grads"] = _hash(*[p.grad for _, p in model.named_parameters()])
    model.zero_grad(set_to_none=True)
    model.eval()
    return out


def config_record(name: str) -> dict:
    torch.manual_seed(0)
    model = build_model(_config(CONFIGS[name]))
    init = _hash(*model.state_dict().values())
    return {"init": init, **record(model, make_batch(), make_tokens(), MAX_LEN)}


def shipped_record() -> dict:
    model, profile, ckpt = load_run_model(SHIPPED)
    model.load_state_dict(ckpt["model"], strict=True)
    c = profile.model
    batch = make_batch(feat_dim=c.feat_dim, seed=5)
    return {"weights": _hash(*model.state_dict().values()),
            **record(model, batch, make_tokens(vocab=c.vocab_size, t=10, seed=6), 24)}


def compute() -> dict:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return {"configs": {name: config_record(name) for name in CONFIGS}, "shipped": shipped_record(),
                "machine": cpu_signature()}
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text(encoding="utf-8"))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_every_configuration_gives_the_golden_values_bit_for_bit(name, golden, one_thread):
    got = json.loads(json.dumps(config_record(name)))
    assert got["state_dict"] == golden["configs"][name]["state_dict"]     # names, shapes, order: on any machine
    skip_unless_pinned_here(golden)
    assert got == golden["configs"][name]


def test_the_shipped_model_loads_strictly_and_gives_the_golden_values(golden, one_thread):
    got = json.loads(json.dumps(shipped_record()))
    skip_unless_pinned_here(golden)
    assert got == golden["shipped"]


def test_the_golden_values_are_not_trivial(golden):
    best = golden["configs"]["best"]
    assert any(k.startswith("crb.source_tag") for k, _ in best["state_dict"])
    assert any(k.startswith("crb.relation.") for k, _ in best["state_dict"])
    assert any(k.startswith("plan.") for k, _ in best["state_dict"])
    assert best["plan"][1] is not None and float.fromhex(best["eval_aux"]) > 0
    assert len({json.dumps(r["greedy"]) for r in golden["configs"].values()}) > 3   # the configurations differ
    assert len({r["eval_logits"][0] for r in golden["configs"].values()}) == len(CONFIGS)


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_crt_parity.py --write   (only before a change that must keep outputs)")
    GOLDEN.write_text(json.dumps(compute(), indent=1) + "\n", encoding="utf-8")
    print(f"wrote {GOLDEN}")

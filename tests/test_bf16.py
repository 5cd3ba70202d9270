"""bf16 autocast: one training step (forward + loss + backward) of every method under CPU bf16 autocast, which
runs the same autocast code path as CUDA's, and fp32/bf16 loss parity for a tiny CRT."""
import dataclasses

import pytest
import torch

from crt_core.config import LSTMDecoderConfig, ModelConfig
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.training import caption_loss

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FEAT_DIM, VOCAB, B, R, T = 24, 20, 3, 7, 6


def tiny_config(method: str) -> ModelConfig:
    return ModelConfig(method=method, feat_dim=FEAT_DIM, d_model=16, n_heads=2, n_enc_layers=1, n_dec_layers=1,
                       d_ff=32, dropout=0.0, geo_dim=8, max_regions=R, vocab_size=VOCAB, max_len=T + 1,
                       lstm=LSTMDecoderConfig(hidden_dim=16, att_dim=16, embed_dim=16))


def tiny_batch(seed: int = 0) -> tuple[FeatureBatch, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(B, R, FEAT_DIM, generator=g).relu()
    xy = torch.rand(B, R, 2, generator=g) * 0.7
    boxes = torch.cat([xy, xy + 0.05 + 0.2 * torch.rand(B, R, 2, generator=g)], dim=-1)
    roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * (R - 3) + [ROLE_PAD]).repeat(B, 1)
    roles[0, -2] = ROLE_PAD                                        # rows with different padding
    feats = feats * (roles != ROLE_PAD)[..., None]
    grid = torch.randn(B, 3, 4, FEAT_DIM, generator=g).relu()
    batch = FeatureBatch(region_feats=feats, region_boxes=boxes, region_roles=roles, grid=grid,
                         target_feat=feats[:, 0].clone(), target_box=boxes[:, 0].clone())
    tokens = torch.randint(4, VOCAB, (B, T + 1), generator=g)
    tokens[:, 0] = 1                                               # BOS
    return batch, tokens[:, :-1], tokens[:, 1:]


def step_loss(model, batch, tokens_in, tokens_out, bf16: bool) -> torch.Tensor:
    """One training step's loss as train.py computes it: the forward under autocast, the loss in fp32."""
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        out = model(batch, tokens_in)
    return caption_loss(out.logits, tokens_out) + out.aux_loss.float()


@pytest.mark.parametrize("method", ["crt", "ort", "sat", "aben"])
def test_training_step_under_bf16_autocast(method):
    torch.manual_seed(0)
    model = build_model(tiny_config(method))
    batch, tokens_in, tokens_out = tiny_batch()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(batch, tokens_in)
    assert out.logits.dtype == torch.bfloat16                     # autocast really ran the matmuls in bf16
    loss = caption_loss(out.logits, tokens_out) + out.aux_loss.float()
    assert loss.dtype == torch.float32 and torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    assert sum(g is not None and bool(g.abs().sum() > 0) for g in grads) > len(grads) // 2
    torch.optim.Adam(model.parameters(), lr=1e-3).step()
    assert all(torch.isfinite(p).all() for p in model.parameters())


def test_crb_output_dtype_follows_autocast():
    from crt_core.models.crt import CaseRelationBlock

    crb = CaseRelationBlock(tiny_config("crt"))
    batch, _, _ = tiny_batch()
    h32, valid = crb(batch.region_feats, batch.region_roles)
    assert h32.dtype == torch.float32
    with torch.autocast("cpu", dtype=torch.bfloat16):
        h16, valid16 = crb(batch.region_feats, batch.region_roles)
    assert torch.equal(valid, valid16)
    assert torch.allclose(h16.float(), h32, atol=0.05, rtol=0.05)
    assert (h16[~valid] == crb.role_embedding.weight[ROLE_PAD].to(h16.dtype)).all()   # padding rows stay zero


@pytest.mark.parametrize("streams", [("context", "destination", "target"), ("context",), ("target",)])
def test_crt_fp32_bf16_loss_parity(streams):
    """The same tiny CRT, the same batch: the bf16-autocast loss is within 2% of the fp32 one, and a few Adam
    steps under each keep the two loss curves together."""
    cfg = dataclasses.replace(tiny_config("crt"), streams=streams)
    batch, tokens_in, tokens_out = tiny_batch(1)
    curves = {}
    for bf16 in (False, True):
        torch.manual_seed(0)
        model = build_model(cfg)
        opt = torch.optim.Adam(model.parameters(), lr=3e-3)
        curve = []
        for _ in range(5):
            loss = step_loss(model, batch, tokens_in, tokens_out, bf16)
            opt.zero_grad()
            loss.backward()
            opt.step()
            curve.append(float(loss.detach()))
        curves[bf16] = torch.tensor(curve)
    fp32, bf16 = curves[False], curves[True]
    assert abs(bf16[0] - fp32[0]) / fp32[0] < 0.02
    assert torch.allclose(bf16, fp32, rtol=0.05)
    assert fp32[-1] < fp32[0] and bf16[-1] < bf16[0]              # both actually learn


@pytest.mark.parametrize("method", ["crt", "ort", "sat", "aben"])
def test_decoding_under_bf16_autocast(method):
    """Validation decodes under the same autocast (train.generate_sentences): greedy and beam must run."""
    from crt_core.decoding.search import beam_search, greedy_decode

    torch.manual_seed(0)
    model = build_model(tiny_config(method)).eval()
    batch, _, _ = tiny_batch()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        greedy = greedy_decode(model, batch, max_len=5)
        beams = beam_search(model, batch, beam_size=2, max_len=5)
    assert len(greedy) == B and len(beams) == B

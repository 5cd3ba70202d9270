"""CRT/ORT: shapes, permutation equivariance, roles, stream masking, overfitting, parameter count."""
import dataclasses
import os

import pytest
import torch
import torch.nn.functional as F

from crt_core.config import CRTAddOns, ModelConfig, get_profile
from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID
from crt_core.decoding.search import greedy_decode
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.models.crt import CRTModel

DEVICE = torch.device(os.environ.get("CRT_TEST_DEVICE", "cpu"))
FEAT = 16


def tiny_config(**kw) -> ModelConfig:
    base = dict(feat_dim=FEAT, d_model=32, n_heads=2, n_enc_layers=2, n_dec_layers=1, d_ff=64, dropout=0.0,
                vocab_size=20)
    base.update(kw)
    return ModelConfig(**base)


def make_batch(b: int = 3, n_ctx: int = 4, seed: int = 0) -> FeatureBatch:
    g = torch.Generator().manual_seed(seed)
    r = 2 + n_ctx + 1                                      # [targ, dest, cont * n_ctx, one padding slot]
    feats = torch.randn(b, r, FEAT, generator=g)
    xy = torch.rand(b, r, 2, generator=g) * 0.7
    wh = 0.05 + torch.rand(b, r, 2, generator=g) * 0.25
    boxes = torch.cat([xy, xy + wh], dim=-1)
    roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * n_ctx + [ROLE_PAD]).repeat(b, 1)
    feats[:, -1] = 0.0
    boxes[:, -1] = 0.0
    return FeatureBatch(feats, boxes, roles).to(DEVICE)


def tokens_for(b: int, t: int = 6, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    tok = torch.randint(4, 20, (b, t), generator=g)
    tok[:, 0] = BOS_ID
    return tok.to(DEVICE)


def model_for(config: ModelConfig, seed: int = 0) -> CRTModel:
    torch.manual_seed(seed)
    return build_model(config).to(DEVICE).eval()


def test_shapes_and_state():
    model = model_for(tiny_config())
    batch, tok = make_batch(), tokens_for(3)
    out = model(batch, tok)
    assert out.logits.shape == (3, 6, 20) and out.logits.dtype == torch.float32
    assert out.aux_loss.shape == () and float(out.aux_loss) == 0.0
    state = model.encode(batch, capture_attention=True)
    assert state["memory"].shape == (3, 7, 32)
    assert state["memory_mask"].tolist()[0] == [True] * 6 + [False]
    att = state["encoder_attention"]
    assert len(att) == 2 and att[0]["weights"].shape == (3, 2, 7, 7) and att[0]["geo"].shape == (3, 2, 7, 7)
    assert torch.all(att[0]["weights"][..., -1] == 0)
    torch.testing.assert_close(att[1]["weights"].sum(-1), torch.ones(3, 2, 7, device=DEVICE))
    assert "encoder_attention" not in model.encode(batch)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="vocab_size"):
        CRTModel(tiny_config(vocab_size=0))
    with pytest.raises(ValueError, match="streams"):
        CRTModel(tiny_config(streams=("targets",)))
    model = model_for(tiny_config())
    batch = make_batch()
    bad = FeatureBatch(batch.region_feats[..., :8], batch.region_boxes, batch.region_roles)
    with pytest.raises(ValueError, match="feat_dim"):
        model.encode(bad)


def test_permuting_context_permutes_encoder_outputs():
    model = model_for(tiny_config())
    batch, tok = make_batch(), tokens_for(3)
    perm = torch.tensor([0, 1, 5, 3, 2, 4, 6], device=DEVICE)       # shuffle the context slots 2..5 only
    permuted = FeatureBatch(batch.region_feats[:, perm], batch.region_boxes[:, perm], batch.region_roles[:, perm])
    with torch.no_grad():
        m1 = model.encode(batch, capture_attention=True)["memory"]        # all R slots (no dropped padding)
        m2 = model.encode(permuted, capture_attention=True)["memory"]
        torch.testing.assert_close(m2, m1[:, perm], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(model(permuted, tok).logits, model(batch, tok).logits, rtol=1e-5, atol=1e-5)


def _swap_target_with_context(batch: FeatureBatch, j: int = 3) -> FeatureBatch:
    """The same set of (feature, box) regions, but region j is now the target and the old target is context."""
    idx = torch.arange(batch.region_feats.shape[1], device=DEVICE)
    idx[0], idx[j] = j, 0
    return FeatureBatch(batch.region_feats[:, idx], batch.region_boxes[:, idx], batch.region_roles)


def test_roles_make_target_distinguishable_from_context():
    model = model_for(tiny_config())
    batch, tok = make_batch(), tokens_for(3)
    swapped = _swap_target_with_context(batch)
    with torch.no_grad():
        diff = (model(batch, tok).logits - model(swapped, tok).logits).abs().max()
        assert diff > 1e-3
        # Control: a role-blind CRB (shared projection, no role embedding) cannot tell them apart.
        model.crb.proj["target"].load_state_dict(model.crb.proj["context"].state_dict())
        model.crb.proj["destination"].load_state_dict(model.crb.proj["context"].state_dict())
        model.crb.role_embedding.weight.zero_()
        blind = (model(batch, tok).logits - model(swapped, tok).logits).abs().max()
        assert blind < 1e-5


@pytest.mark.parametrize("streams,unused", [(("target", "destination"), ROLE_CONTEXT),
                                            (("context",), ROLE_TARGET),
                                            (("context", "target"), ROLE_DESTINATION)])
def test_unused_streams_are_masked_out(streams, unused):
    model = model_for(tiny_config(streams=streams))
    batch, tok = make_batch(), tokens_for(3)
    changed = FeatureBatch(batch.region_feats.clone(), batch.region_boxes.clone(), batch.region_roles)
    sel = batch.region_roles == unused
    changed.region_feats[sel] = 5.0
    changed.region_boxes[sel] = torch.tensor([0.9, 0.9, 0.95, 0.99], device=DEVICE)
    with torch.no_grad():
        torch.testing.assert_close(model(changed, tok).logits, model(batch, tok).logits)
        assert not model.encode(batch, capture_attention=True)["memory_mask"][sel].any()
    # the full model does read that stream
    full = model_for(tiny_config())
    with torch.no_grad():
        assert (full(changed, tok).logits - full(batch, tok).logits).abs().max() > 1e-4


def test_ort_sees_only_context_and_keeps_caller_config():
    config = tiny_config(method="ort")
    model = model_for(config)
    assert model.config.streams == ("context",) and config.streams == ("target", "destination", "context")
    # ORT's released embedding: one shared projection, no per-role projection and no role embedding
    from crt_core.models.crt import SharedRegionEmbedding

    assert isinstance(model.crb, SharedRegionEmbedding) and not hasattr(model.crb, "role_embedding")


def nll_eq15(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Eq. (13): NLL summed over tokens, averaged over samples."""
    nll = F.cross_entropy(logits.transpose(1, 2), targets, ignore_index=PAD_ID, reduction="none")
    return nll.sum(1).mean()


SENTENCES = [[5, 6, 7, 8], [9, 6, 10, 11, 12], [13, 14, 7], [15, 16, 17, 18, 19, 5]]


def padded_targets() -> torch.Tensor:
    t = max(len(s) for s in SENTENCES) + 2
    out = torch.full((len(SENTENCES), t), PAD_ID, dtype=torch.long)
    for i, s in enumerate(SENTENCES):
        out[i, : len(s) + 2] = torch.tensor([BOS_ID, *s, EOS_ID])
    return out.to(DEVICE)


def overfit(model: CRTModel, batch: FeatureBatch, seqs: torch.Tensor, steps: int = 400) -> bool:
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(1, steps + 1):
        model.train()
        loss = nll_eq15(model(batch, seqs[:, :-1]).logits, seqs[:, 1:])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 50 == 0:
            out = greedy_decode(model, batch, max_len=8)
            if all(out[i, : len(s) + 1].tolist() == [*s, EOS_ID] for i, s in enumerate(SENTENCES)):
                return True
    return False


@pytest.mark.parametrize("method", ["crt", "ort"])
def test_overfits_four_samples(method):
    model = model_for(tiny_config(method=method, dropout=0.1, n_enc_layers=1))
    batch = make_batch(b=4, seed=3)
    assert overfit(model, batch, padded_targets()), f"{method} did not memorise 4 samples"
    model.train()
    out = greedy_decode(model, batch, max_len=8)
    assert model.training                                      # greedy_decode restores the mode
    for i, s in enumerate(SENTENCES):
        assert torch.all(out[i, len(s) + 1:] == PAD_ID)


def expected_parameters(c: ModelConfig) -> int:
    """Closed-form count of CRTModel's parameters, to keep the reported paper-size number honest."""
    d, ff, v, g, h = c.d_model, c.d_ff, c.vocab_size, c.geo_dim, c.n_heads
    lin = lambda i, o: i * o + o  # noqa: E731
    ln = 2 * d
    ffn = lin(d, ff) + lin(ff, d)
    enc_layer = lin(d, 3 * d) + lin(d, d) + lin(g, h) + ffn + 2 * ln
    dec_layer = 2 * (lin(d, d) + lin(d, 2 * d) + lin(d, d)) + ffn + 3 * ln
    crb = len(c.streams) * lin(c.feat_dim, d) + 4 * d        # per-role projections + role embedding (4 rows)
    return (crb + c.n_enc_layers * enc_layer + ln + v * d + c.n_dec_layers * dec_layer + ln + lin(d, v))


def test_paper_profile_parameter_count():
    config = dataclasses.replace(get_profile("paper").model, vocab_size=3000)
    with torch.device("meta"):
        model = CRTModel(config)
    n = sum(p.numel() for p in model.parameters())
    assert n == expected_parameters(config)
    assert 45e6 < n < 59e6            # the paper reports 59M; see crt_core.bench.suite for the difference


@pytest.mark.parametrize("streams", [("target",), ("destination", "target"), ("context", "destination", "target")])
def test_dropping_unused_slots_changes_nothing(streams):
    """drop_empty_slots: encoding without the slots no sample uses (the fast path) gives the logits of the
    full R-slot encoder (capture_attention keeps every slot)."""
    from crt_core.models.crt import drop_empty_slots

    model = model_for(tiny_config(streams=streams))
    batch, tok = make_batch(), tokens_for(3)
    with torch.no_grad():
        full = model.decode_prefix(model.encode(batch, capture_attention=True), tok)
        compact_state = model.encode(batch)
        compact = model.decode_prefix(compact_state, tok)
    torch.testing.assert_close(compact, full, rtol=1e-5, atol=1e-5)
    assert compact_state["memory"].shape[1] < batch.region_feats.shape[1]
    h = torch.zeros(2, 3, 4)
    _, _, valid = drop_empty_slots(h, torch.zeros(2, 3, 4), torch.zeros(2, 3, dtype=torch.bool))
    assert valid.shape == (2, 1), "a batch without any valid slot keeps one masked slot"


# ---- where a region is: the paper's geometry against the signed one and the position path (ours) ----------------
def _mirror_batch(side: str) -> FeatureBatch:
    """Target, destination and one context region with the target's own features, left or right of the target by
    the same |δx|: the look-alike case the paper's Λ cannot tell apart."""
    g = torch.Generator().manual_seed(3)
    feats = torch.randn(1, 3, FEAT, generator=g)
    feats[0, 2] = feats[0, 0]
    ctx = [0.125, 0.4375, 0.25, 0.5625] if side == "left" else [0.625, 0.4375, 0.75, 0.5625]   # dyadic: exact
    boxes = torch.tensor([[[0.375, 0.375, 0.5, 0.5], [0.75, 0.75, 0.875, 0.875], ctx]])
    roles = torch.tensor([[ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT]])
    return FeatureBatch(feats, boxes, roles).to(DEVICE)


@pytest.mark.parametrize("variant, tells", [("paper", False), ("signed", True)])
def test_only_the_signed_geometry_tells_a_look_alike_on_the_left_from_one_on_the_right(variant, tells):
    """Streams target + context only: the destination's box is not mirrored with the context region, so its
    offsets to it would tell the two scenes apart under any geometry."""
    model = model_for(tiny_config(displacement_variant=variant, streams=("target", "context")))
    with torch.no_grad():
        left = model.encode(_mirror_batch("left"))["memory"]
        right = model.encode(_mirror_batch("right"))["memory"]
    assert torch.allclose(left, right, atol=1e-6) is not tells


def test_the_position_path_is_used_and_sees_a_shift_that_leaves_the_displacement_unchanged():
    batch = make_batch(b=2)
    shifted = FeatureBatch(batch.region_feats, batch.region_boxes + torch.tensor([0.1, 0.05, 0.1, 0.05]),
                           batch.region_roles)
    tok = tokens_for(2)
    plain = model_for(tiny_config())
    with torch.no_grad():                         # Λ is invariant to moving every box together: no change
        assert torch.allclose(plain(batch, tok).logits, plain(shifted, tok).logits, atol=1e-5)
    model = model_for(tiny_config(crt=CRTAddOns(position_in_crb=True)))
    with torch.no_grad():
        assert not torch.allclose(model(batch, tok).logits, model(shifted, tok).logits, atol=1e-3)
    model.train()
    loss = F.cross_entropy(model(batch, tok[:, :-1]).logits.flatten(0, 1), tok[:, 1:].flatten())
    loss.backward()
    grad = model.crb.position.weight.grad                               # (d, 4)
    assert grad is not None and grad.abs().sum() > 0
    with pytest.raises(ValueError, match="position_in_crb"):
        model_for(tiny_config(method="ort", crt=CRTAddOns(position_in_crb=True)))

"""Box attention: log-space form == product form, padding gets exactly zero weight, no NaN anywhere."""
import os

import pytest
import torch

from crt_core.models import kv_cache
from crt_core.models.attention import (BoxEncoderLayer, BoxMultiHeadAttention, MultiHeadAttention,
                                       box_attention_weights, box_attention_weights_product, geometric_weights,
                                       padding_bias, query_has_keys)

DEVICE = torch.device(os.environ.get("CRT_TEST_DEVICE", "cpu"))


def _inputs(b=3, h=4, n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    omega_a = torch.randn(b, h, n, n, generator=g, dtype=torch.float64).to(DEVICE) * 2
    omega_g = torch.relu(torch.randn(b, h, n, n, generator=g, dtype=torch.float64)).to(DEVICE)
    key_mask = torch.ones(b, n, dtype=torch.bool, device=DEVICE)
    key_mask[1, 4:] = False
    key_mask[2, 1:] = False
    return omega_a, omega_g, key_mask


def test_log_space_equals_product_form():
    omega_a, omega_g, key_mask = _inputs()
    w_log = box_attention_weights(omega_a, omega_g, key_mask)
    w_prod = box_attention_weights_product(omega_a, omega_g, key_mask)
    torch.testing.assert_close(w_log, w_prod, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(w_log.sum(-1), torch.ones_like(w_log.sum(-1)))
    # ω_G = 0 everywhere in a row falls back to the visual softmax (both forms floor ω_G at 1e-6)
    w0 = box_attention_weights(omega_a, torch.zeros_like(omega_g))
    torch.testing.assert_close(w0, torch.softmax(omega_a, -1))


def test_padded_keys_get_exactly_zero_and_empty_rows_no_nan():
    omega_a, omega_g, key_mask = _inputs()
    key_mask[0] = False                                           # a sample with no valid region at all
    omega_a.requires_grad_(True)
    w = box_attention_weights(omega_a, omega_g, key_mask)
    assert torch.all(w[1, :, :, 4:] == 0) and torch.all(w[2, :, :, 1:] == 0)
    assert torch.all(w[0] == 0)
    assert torch.isfinite(w).all()
    (w * torch.randn_like(w)).sum().backward()
    assert torch.isfinite(omega_a.grad).all()


@pytest.mark.parametrize("capture", [False, True])
def test_box_mha_fast_path_matches_explicit_weights(capture):
    torch.manual_seed(0)
    b, n, d, h, g = 2, 5, 16, 4, 8
    attn = BoxMultiHeadAttention(d, h, geo_dim=g, dropout=0.0).double().to(DEVICE).eval()
    x = torch.randn(b, n, d, dtype=torch.float64, device=DEVICE)
    geo = torch.randn(b, n, n, g, dtype=torch.float64, device=DEVICE)
    key_mask = torch.tensor([[True] * 5, [True, True, True, False, False]], device=DEVICE)
    y, cap = attn(x, geo, key_mask, capture=capture)
    # explicit reference built from the public pieces
    q, k, v = attn.qkv(x).view(b, n, 3, h, d // h).permute(2, 0, 3, 1, 4)
    w = box_attention_weights_product(q @ k.transpose(-1, -2) / (d // h) ** 0.5,
                                      geometric_weights(geo, attn.w_g), key_mask)
    ref = attn.out((w @ v).transpose(1, 2).reshape(b, n, d))
    torch.testing.assert_close(y, ref)
    assert (cap is not None) == capture
    if capture:
        torch.testing.assert_close(cap.weights, w)
        assert torch.all(cap.weights[1, :, :, 3:] == 0)
        assert cap.geo.shape == (b, h, n, n) and torch.all(cap.geo >= 0)


def test_padded_region_content_never_leaks():
    torch.manual_seed(1)
    layer = BoxEncoderLayer(16, 2, 32, geo_dim=8, dropout=0.0).to(DEVICE).eval()
    x = torch.randn(1, 4, 16, device=DEVICE)
    geo = torch.randn(1, 4, 4, 8, device=DEVICE)
    mask = torch.tensor([[True, True, True, False]], device=DEVICE)
    y1, _ = layer(x, geo, mask)
    x2, geo2 = x.clone(), geo.clone()
    x2[0, 3] = 100.0
    geo2[0, :, 3] = -5.0
    y2, _ = layer(x2, geo2, mask)
    torch.testing.assert_close(y1[0, :3], y2[0, :3])


def test_plain_mha_cached_equals_causal_and_capture():
    torch.manual_seed(2)
    mha = MultiHeadAttention(16, 4, dropout=0.0).to(DEVICE).eval()
    x = torch.randn(2, 5, 16, device=DEVICE)
    k, v = mha.project_kv(x)
    full, _ = mha(x, k, v, causal=True)
    _, w = mha(x, k, v, causal=True, capture=True)
    assert torch.all(w.triu(1) == 0)
    steps = [mha(x[:, t:t + 1], k[:, :, :t + 1], v[:, :, :t + 1])[0] for t in range(5)]
    torch.testing.assert_close(torch.cat(steps, 1), full, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError):
        mha(x, k, v, key_mask=torch.ones(2, 5, dtype=torch.bool, device=DEVICE), causal=True)


def test_plain_mha_step_methods_equal_the_full_prefix_path():
    """self_attention_step over the preallocated cache (grown past its capacity) and cross_attention_step with a
    sample's rows sharing its keys give forward's outputs, weights, padding and an all-padded sample included."""
    torch.manual_seed(3)
    mha = MultiHeadAttention(16, 4, dropout=0.0).to(DEVICE).eval()
    x = torch.randn(2, 5, 16, device=DEVICE)
    k, v = mha.project_kv(x)                                                     # (2, 4, 5, 4)
    full, _ = mha(x, k, v, causal=True)
    cache = kv_cache.new_cache(1, 2, 4, 4, capacity=2, like=x)
    steps = []
    for t in range(5):
        steps.append(mha.self_attention_step(x[:, t], cache, 0))                # (2, 16)
        cache["length"] = t + 1
    torch.testing.assert_close(torch.stack(steps, 1), full, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(cache["kv"][0][:5, 0].permute(1, 2, 0, 3), k)     # the cache holds k, v
    torch.testing.assert_close(cache["kv"][0][:5, 1].permute(1, 2, 0, 3), v)

    memory = torch.randn(3, 6, 16, device=DEVICE)
    mask = torch.ones(3, 6, dtype=torch.bool, device=DEVICE)
    mask[1, 4:] = False
    mask[2] = False                                                              # no valid key at all
    mk, mv = mha.project_kv(memory)                                              # (3, 4, 6, 4)
    g = 2
    q_in = torch.randn(3 * g, 16, device=DEVICE)                                 # a sample's g rows adjacent
    rep = lambda t: t.repeat_interleave(g, dim=0)  # noqa: E731
    ref, ref_w = mha(q_in[:, None], rep(mk), rep(mv), key_mask=rep(mask), capture=True)
    out, w = mha.cross_attention_step(q_in, mk.transpose(-2, -1).contiguous(), mv.contiguous(),
                                      padding_bias(mask, q_in.dtype), query_has_keys(mask).to(q_in.dtype))
    torch.testing.assert_close(out, ref[:, 0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(w, ref_w[:, :, 0], rtol=1e-5, atol=1e-6)
    assert torch.all(w[2 * g:] == 0) and torch.all(w[g:2 * g, :, 4:] == 0)
    assert mha.cross_attention_step(q_in, mk.transpose(-2, -1).contiguous(), mv.contiguous(), None, None,
                                    need_weights=False)[1] is None

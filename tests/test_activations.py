"""activations.tanh (2σ(2x) − 1 through the sigmoid kernel) against torch.tanh: values, saturation, NaN and
infinities, the gradient (gradcheck in float64 and against torch's backward in float32), and the attentions
that use it unchanged in shape and close in value."""
import math

import pytest
import torch

from crt_core.models.activations import tanh


def test_values_agree_with_torch_tanh_across_the_range():
    x = torch.cat([torch.linspace(-30, 30, 20001), torch.randn(10000) * 3, torch.tensor([0.0, -0.0, 1e-8, -1e-8])])
    assert torch.allclose(tanh(x), torch.tanh(x), rtol=0, atol=3e-7)
    assert tanh(torch.tensor([40.0, -40.0])).tolist() == [1.0, -1.0]


def test_nan_and_infinities_behave_like_torch_tanh():
    x = torch.tensor([float("nan"), float("inf"), float("-inf")])
    y = tanh(x)
    assert math.isnan(y[0]) and y[1:].tolist() == [1.0, -1.0]


def test_gradient_is_tanhs():
    x = torch.randn(64, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(tanh, (x,))
    a = (torch.randn(4, 7, 5) * 2).requires_grad_()
    b = a.detach().clone().requires_grad_()
    g = torch.randn(4, 7, 5)
    tanh(a).backward(g)
    torch.tanh(b).backward(g)
    assert torch.allclose(a.grad, b.grad, rtol=0, atol=1e-6)


def test_the_input_is_left_as_it_was():
    x = torch.randn(3, 4)
    before = x.clone()
    tanh(x)
    assert torch.equal(x, before)


@pytest.mark.parametrize("shape", [(2, 196, 16), (5, 3, 8)])
def test_soft_attention_is_close_to_the_torch_tanh_form(shape):
    from crt_core.models.lstm_attention import soft_attention

    g = torch.Generator().manual_seed(0)
    feats_proj, hidden = torch.randn(*shape, generator=g), torch.randn(shape[0], shape[2], generator=g)
    w = torch.randn(shape[2], generator=g)
    want = torch.softmax(torch.tanh(feats_proj + hidden.unsqueeze(1)) @ w, dim=-1)
    got = soft_attention(feats_proj, hidden, w)
    assert got.shape == want.shape and torch.allclose(got, want, rtol=1e-5, atol=1e-6)


def test_the_benchmark_reports_both_sides_and_the_ratio():
    from crt_core.bench.activations import bench_tanh, format_tanh

    d = bench_tanh(shape=(2, 8, 8), repeats=1, aben=False)
    assert d["kernel"]["speedup"] > 0 and d["max_abs_diff"] < 3e-7
    assert "vs torch.tanh" in format_tanh(d)[0]

"""The 16-bit-mask dropout of crt_core.models.dropout is dropout: its rate, expectation, gradient and eval
identity, checked against the formula and against F.dropout's behaviour (seeded, so never flaky)."""
import math

import pytest
import torch
import torch.nn.functional as F

from crt_core.models.dropout import Dropout, dropout, effective_rate, keep_mask, torch_dropout


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5])
def test_the_drop_rate_is_p_within_binomial_noise_in_every_16_bit_lane(p):
    torch.manual_seed(0)
    n = 400_000
    keep = keep_mask((n,), p)                                              # (n,) bool
    assert abs(effective_rate(p) - p) <= 2 ** -17
    sd = math.sqrt(p * (1 - p) / (n // 4))
    for lane in range(4):                                                  # the four int16s of one 64-bit draw
        share_dropped = 1 - keep[lane::4].float().mean().item()
        assert abs(share_dropped - effective_rate(p)) < 5 * sd, (lane, share_dropped)


def test_the_kept_elements_are_scaled_so_the_expectation_is_unchanged():
    torch.manual_seed(1)
    x = torch.ones(500_000)
    y = dropout(x, 0.1, training=True)
    kept = y[y != 0]
    assert torch.allclose(kept, torch.full_like(kept, 1 / (1 - effective_rate(0.1))))
    assert abs(y.mean().item() - 1.0) < 5 * math.sqrt(0.1 / 0.9 / x.numel())


def test_the_gradient_is_the_mask_times_the_scale():
    torch.manual_seed(2)
    x = torch.randn(15, 32, 128, requires_grad=True)
    y = dropout(x, 0.2, training=True)
    y.sum().backward()
    mask = (y != 0).float()
    assert torch.allclose(x.grad, mask / (1 - effective_rate(0.2)))
    assert torch.allclose(y, x.detach() * x.grad)


def test_evaluation_and_p_zero_are_the_identity_and_p_one_defers_to_torch():
    x = torch.randn(4, 7)
    assert dropout(x, 0.5, training=False) is x
    assert dropout(x, 0.0, training=True) is x
    assert torch.equal(dropout(x, 1.0, training=True), F.dropout(x, 1.0, True))
    module = Dropout(0.5).eval()
    assert module(x) is x
    assert Dropout(0.5).state_dict() == torch.nn.Dropout(0.5).state_dict() == {}


def test_the_mask_comes_from_torchs_global_generator_so_seeding_reproduces_it():
    torch.manual_seed(3)
    a = dropout(torch.ones(1000), 0.1)
    torch.manual_seed(3)
    b = dropout(torch.ones(1000), 0.1)
    assert torch.equal(a, b)
    state = torch.get_rng_state()
    c = dropout(torch.ones(1000), 0.1)
    torch.set_rng_state(state)
    assert torch.equal(c, dropout(torch.ones(1000), 0.1))


def test_torch_dropout_switches_to_F_dropout_and_back():
    x = torch.ones(10_000)
    torch.manual_seed(4)
    with torch_dropout():
        ref = dropout(x, 0.1)
    torch.manual_seed(4)
    assert torch.equal(ref, F.dropout(x, 0.1, True))
    torch.manual_seed(4)
    assert not torch.equal(dropout(x, 0.1), ref)          # the 16-bit mask again outside the block


def test_an_inplace_module_is_refused():
    with pytest.raises(ValueError, match="inplace"):
        Dropout(0.1, inplace=True).train()(torch.ones(3))


def test_the_step_benchmark_times_the_three_arms_and_formats_them():
    from crt_core.bench.training import STEP_KERNEL_ARMS, bench_step_kernels, format_step_kernels

    d = bench_step_kernels(methods=("crt", "sat"), profile_name="smoke", repeats=1, grid=(4, 5), seq_len=6)
    for row in d["rows"].values():
        assert all(row[f"{arm} ms"] > 0 for arm in STEP_KERNEL_ARMS)
        assert row["dropout speedup"] == pytest.approx(row["torch dropout ms"] / row["ours ms"])
    lines = format_step_kernels(d)
    assert lines[0].startswith("[9]") and len(lines) == 3 and "F.dropout" in lines[1]

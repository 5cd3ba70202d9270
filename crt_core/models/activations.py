"""tanh computed as 2·σ(2x) − 1, for the large tensors of the additive attentions (SAT and ABEN's soft attention,
the listener's scoring).

The identity tanh(x) = 2σ(2x) − 1 is exact; only the rounding differs. On the CPUs measured here torch's sigmoid
kernel is far faster than its tanh kernel: for a (64, 196, 256) float32 tensor, one thread, on an AMD EPYC with
AVX-512, 3.5-4× with the machine otherwise idle and 12× while other processes loaded its two cores (4.8× then with
torch's AVX2 kernels); the default ABEN's greedy decoding 1.2-1.3× and its training step 1.05-1.1×, idle
(``crt_core.bench.activations``, ``crt bench`` [8]). The values agree
with ``torch.tanh`` to about 2e-7 absolute (``tests/test_activations.py``); for |x| below about 1e-7 the result
is 0 rather than x, which an attention energy or a score never notices. The backward is tanh's own,
1 − tanh², from the saved output. On a GPU torch's tanh is used as it is.
"""
from __future__ import annotations

import torch
from torch import Tensor


class SigmoidTanh(torch.autograd.Function):
    """y = 2σ(2x) − 1 in place on one buffer; dy/dx = 1 − y²."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        y = torch.mul(x, 2.0)
        torch.sigmoid_(y)
        y.mul_(2.0).sub_(1.0)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        (y,) = ctx.saved_tensors
        return grad * (1.0 - y * y)


def tanh(x: Tensor) -> Tensor:
    """tanh(x), through the sigmoid kernel on the CPU (module docstring); ``torch.tanh`` elsewhere."""
    if x.device.type != "cpu":
        return torch.tanh(x)
    return SigmoidTanh.apply(x)

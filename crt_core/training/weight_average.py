"""Averages of a model's weights: of a run's best checkpoint and its final weights, and along the trajectory.

A run keeps as ``best.pt`` the validation point with the highest selection metric. On the default corpus (12
valid images) that choice is noisy: two checkpoints of the variant best half an epoch apart identified 37.1% and
26.8% of the look-alike test targets. Averaging the weights of two points of one trajectory (Izmailov et al. 2018,
"Averaging weights leads to wider optima and better generalization") gives one model between them. With
``train.average_best_last`` the training loop (:meth:`crt_core.training.loop._Run.average_best_and_final`)
scores the average of ``best.pt`` and the final weights with its own validation and keeps it as ``best.pt`` only
when it scores higher: the selection rule stays the run's own, never the identification checker (measured:
docs/decisions.md).

With ``train.weight_ema`` = d the loop also keeps :class:`WeightEMA`, the exponential moving average
θ̄ ← d θ̄ + (1 − d) θ after every optimiser step (Polyak and Juditsky 1992; the form of Polyak averaging that
most transformer and image-model training code keeps), and validates, selects and saves the average instead of
the raw weights. With d = 0.999 the average spans about the last 1,000 steps (two epochs of the default
profile). Measured: docs/decisions.md.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping

import torch
from torch import Tensor, nn


def average_states(a: Mapping[str, Tensor], b: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """(a + b) / 2 for every floating-point tensor, on ``b``'s device and dtype; other tensors (step counters,
    integer buffers) are ``b``'s. ValueError when the two do not hold the same names and shapes."""
    if set(a) != set(b):
        raise ValueError(f"average_states: the two states differ in names: {sorted(set(a) ^ set(b))[:5]}")
    out = {}
    for name, tb in b.items():
        ta = a[name]
        if ta.shape != tb.shape:
            raise ValueError(f"average_states: {name} has shape {tuple(ta.shape)} and {tuple(tb.shape)}")
        if torch.is_floating_point(tb):
            out[name] = (ta.to(device=tb.device, dtype=tb.dtype) + tb) / 2
        else:
            out[name] = tb.clone()
    return out


class WeightEMA:
    """The exponential moving average of a model's floating-point weights and buffers, starting from the weights
    it is built with; ``update`` after every optimiser step, ``swapped_in`` to run or save the average."""

    def __init__(self, model: nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"WeightEMA: decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items() if torch.is_floating_point(v)}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """θ̄ ← d θ̄ + (1 − d) θ for every averaged tensor."""
        for name, value in model.state_dict().items():
            if name in self.shadow:
                self.shadow[name].lerp_(value.detach(), 1.0 - self.decay)

    @contextlib.contextmanager
    def swapped_in(self, model: nn.Module) -> Iterator[None]:
        """The average in ``model`` inside the block, the model's own weights back after it (also on error)."""
        own = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict({**own, **self.shadow})
        try:
            yield
        finally:
            model.load_state_dict(own)

    def state_dict(self) -> dict[str, Tensor]:
        return {k: v.clone() for k, v in self.shadow.items()}

    def load_state_dict(self, state: Mapping[str, Tensor]) -> None:
        """Restore a saved average (``last.pt``); ValueError when its names or shapes are not this model's."""
        if set(state) != set(self.shadow):
            differ = sorted(set(state) ^ set(self.shadow))[:5]
            raise ValueError(f"WeightEMA: the saved average differs in names: {differ}")
        for name, value in state.items():
            if value.shape != self.shadow[name].shape:
                raise ValueError(f"WeightEMA: {name} has shape {tuple(value.shape)}, the model's "
                                 f"{tuple(self.shadow[name].shape)}")
            self.shadow[name].copy_(value)


def averaged_weights(ema: WeightEMA | None, model: nn.Module) -> contextlib.AbstractContextManager:
    """``ema.swapped_in(model)``, or a block that changes nothing when there is no moving average."""
    return contextlib.nullcontext() if ema is None else ema.swapped_in(model)

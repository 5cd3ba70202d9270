"""How far training moved the box attention's geometric weights ω_G (eq. 3) from where they started.

Box attention (eqs. 3-6) lets the geometry decide how much each region may attend to each other one, through
ω_G = ReLU(f_em(Λ) W_G). Whether a run *learned* that geometry is a measurement, not a given: training starts
from ``seed_everything(seed)`` then ``build_model`` (:mod:`crt_core.training.loop`), so the model a run started
from can be rebuilt exactly from its checkpoint's own config and seed (:func:`initial_model`), and compared with
the trained weights (:func:`measure_geometry_drift`), per encoder layer:

- ``w_g_change``: ‖W_G − W_G⁰‖ / ‖W_G⁰‖ (Frobenius, weight and bias of every head's W_G together);
- ``projection_change``: the same for the layer's visual projections W_qe, W_ke, W_ve (eq. 4), for scale;
- ``omega_g_r``: the Pearson correlation of ω_G (every head, every pair of real regions of the samples given)
  between the trained and the initial model; 1 means the same map up to scale and offset.

:func:`drift_caption` says it in sentences.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from crt_core.models import build_model
from crt_core.models.base import ROLE_PAD, CaptionModel, FeatureBatch
from crt_core.report.prose.takeaways import Takeaways
from crt_core.training import load_run_model
from crt_core.training.checkpoint import seed_everything

BARELY = 0.5     # W_G "moved more slowly" when its relative change is under this fraction of the projections'
KEPT = 0.9       # ω_G "keeps its initial pattern" when its correlation with the initial ω_G is at least this


def initial_model(checkpoint: str | Path) -> tuple[CaptionModel, CaptionModel, dict]:
    """(the trained model, the model its training started from, the checkpoint) for a run's ``best.pt``: the
    start rebuilt as training builds it, ``seed_everything(run_config.seed)`` then ``build_model`` of the run's
    own model config. Both in eval mode."""
    trained, run_profile, ckpt = load_run_model(checkpoint)
    seed = (ckpt.get("run_config") or {}).get("seed")
    if not isinstance(seed, int):
        raise ValueError(f"{checkpoint}: field 'run_config.seed' is missing or not an integer ({seed!r}); the "
                         f"initialisation cannot be rebuilt")
    seed_everything(seed)
    return trained.eval(), build_model(run_profile.model).eval(), ckpt


def _encoder_layers(model: CaptionModel, which: str) -> list:
    encoder = getattr(model, "encoder", None)
    layers = list(getattr(encoder, "layers", []))
    if not layers or not all(hasattr(layer, "attn") and hasattr(layer.attn, "w_g") for layer in layers):
        raise ValueError(f"measure_geometry_drift: the {which} model ({type(model).__name__}) has no box-attention "
                         f"encoder (eq. 3's W_G)")
    return layers


def _relative_change(after: list[torch.Tensor], before: list[torch.Tensor]) -> float:
    a = torch.cat([t.detach().double().ravel() for t in after])
    b = torch.cat([t.detach().double().ravel() for t in before])
    return float((a - b).norm() / b.norm())


def _omega_g(model: CaptionModel, batch: FeatureBatch) -> list[np.ndarray]:
    """Per encoder layer, ω_G of every head on the real region pairs of ``batch``, flattened."""
    with torch.no_grad():
        captures = model.encode(batch, capture_attention=True)["encoder_attention"]
    valid = batch.region_roles != ROLE_PAD                                     # (B, R)
    out = []
    for layer in captures:
        geo = torch.as_tensor(layer["geo"]).double()                           # (B, H, R', R')
        v = valid if geo.shape[-1] == valid.shape[1] else valid[:, valid.any(dim=0)]   # empty slots dropped
        pairs = (v[:, :, None] & v[:, None, :])[:, None].expand_as(geo)        # (B, H, R', R')
        out.append(geo[pairs].numpy())
    return out


@dataclass
class GeometryDrift:
    """What :func:`measure_geometry_drift` measured on one run."""

    run: str
    step: int | None
    seed: int
    samples: int          # samples ω_G was compared on
    pairs: int            # real region pairs × heads per layer, summed over those samples
    table: pd.DataFrame   # per encoder layer: w_g_change, projection_change, omega_g_r


def measure_geometry_drift(checkpoint: str | Path, batch: FeatureBatch) -> GeometryDrift:
    """W_G's and the projections' relative change from the start of training, and the correlation of ω_G on
    ``batch`` between the trained and the initial model, per encoder layer (module docstring)."""
    trained, initial, ckpt = initial_model(checkpoint)
    rows = []
    trained_omega, initial_omega = _omega_g(trained, batch), _omega_g(initial, batch)
    for i, (after, before) in enumerate(zip(_encoder_layers(trained, "trained"),
                                            _encoder_layers(initial, "initial"))):
        g_after, g_before = [after.attn.w_g.weight, after.attn.w_g.bias], [before.attn.w_g.weight, before.attn.w_g.bias]
        a, b = trained_omega[i], initial_omega[i]
        r = float(np.corrcoef(a, b)[0, 1]) if a.size > 1 and a.std() > 0 and b.std() > 0 else float("nan")
        rows.append({"layer": i + 1, "w_g_change": _relative_change(g_after, g_before),
                     "projection_change": _relative_change([after.attn.qkv.weight], [before.attn.qkv.weight]),
                     "omega_g_r": r})
    return GeometryDrift(Path(checkpoint).parent.name, ckpt.get("step"), int(ckpt["run_config"]["seed"]),
                         batch.batch_size, int(trained_omega[0].size), pd.DataFrame(rows).set_index("layer"))


def drift_caption(drift: GeometryDrift) -> Takeaways:
    """The measurement in sentences: what was compared, each layer's numbers, whether ω_G kept its initial
    pattern (r ≥ ``KEPT`` in every layer) and whether W_G moved less than ``BARELY`` × as far as the visual
    projections in every layer."""
    t = drift.table
    out = [f"Measured on run {drift.run}'s best checkpoint (step {drift.step}) against the model its training "
           f"started from, rebuilt from the run's own config and seed ({drift.seed}) as training builds it; ω_G "
           f"compared over {drift.pairs:,} (head, region pair) values of {drift.samples} test samples."]
    for layer, row in t.iterrows():
        out.append(f"Encoder layer {layer}: W_G (eq. 3) moved {row['w_g_change']:.1%} of its initial size, the "
                   f"visual projections W_qe, W_ke, W_ve (eq. 4) {row['projection_change']:.1%}; ω_G correlates "
                   f"r = {row['omega_g_r']:.2f} with its initial value.")
    r, ratio = t["omega_g_r"].to_numpy(), (t["w_g_change"] / t["projection_change"]).to_numpy()
    if bool((r >= KEPT).all()):
        out.append(f"ω_G keeps its initial pattern in every layer (r at least {r.min():.2f}): the geometric gating "
                   f"this run uses is mostly its random initialisation's, not a learned layout.")
    else:
        layer = int(t.index[int(np.nanargmin(r))])
        out.append(f"ω_G changed its pattern in layer {layer} (r = {np.nanmin(r):.2f}): training reshaped the "
                   f"geometric weights there.")
    if bool((ratio < BARELY).all()):
        out.append(f"W_G moved less than half as far as the visual projections in every layer (at most "
                   f"{ratio.max():.2f} × as far): the geometry learns more slowly than the features' attention.")
    else:
        out.append(f"W_G moved {ratio.max():.2f} × as far as the visual projections (layer "
                   f"{int(t.index[int(np.argmax(ratio))])}): it is not slower than the rest of the attention.")
    return Takeaways(out, title="How far training moved ω_G",
                     numbers={"table": t.to_dict(), "ratio": ratio.tolist(), "pairs": drift.pairs})

"""Boxes, the pairwise displacement Λ (unnumbered, Λ) and its sinusoidal embedding f_em (inside eq. 3).

Boxes are normalised ``xyxy`` (x_G = [xmin/W, ymin/H, xmax/W, ymax/H], paper section IV-A). For every ordered
pair of regions (m, n) the encoder sees a 4-vector Λ(m, n) of log-ratios, which box attention turns into the
geometric weight ω_G = ReLU(f_em(Λ) W_G) (eq. 3, see ``crt_core.models.attention.geometric_weights``).

Three variants (the first two are the published ones; the third is this repository's extension):

- ``"paper"``: the paper's text (unnumbered, Λ), δw = |xmin_m − xmin_n|, δh = |ymin_m − ymin_n|::

      Λ(m, n) = (log(δw / w_m), log(δh / h_m), log(w_n / w_m), log(h_n / h_m))

- ``"ort"``: ORT's released code (Herdade et al. 2019, ``BoxRelationalEmbedding``): centre distances, +1 added
  to widths and heights, |δ|/w clamped at 1e-3 before the log, and the size ratios as that code computes them,
  w_m / w_n (the code divides the row box by the column box; the paper writes w_n / w_m). Note that with
  normalised boxes the +1 makes the size terms nearly 0; this is the released behaviour and is kept as is.

- ``"signed"`` (not in the paper): the paper's Λ with the sign of the offsets kept, so that a region to the left
  and its mirror image to the right differ. The paper's |xmin_m − xmin_n| makes Λ(target, left neighbour) equal
  Λ(target, mirrored right neighbour), and nothing else in its encoder says where a region is, so a model with the
  paper's geometry cannot tell left from right. With δx = xmin_n − xmin_m and δy = ymin_n − ymin_m (positive when
  the key box n lies right of / below the query box m)::

      Λ_signed(m, n) = (slog(δx / w_m), slog(δy / h_m), log(w_n / w_m), log(h_n / h_m)),
      slog(u) = sign(u) · log(1 + |u|)

  ``slog`` is odd, monotone and finite at 0, so it needs no RATIO_EPS; it grows like the paper's log for large
  offsets. The 4-vector is embedded by the same f_em as the paper's Λ.

Numerical guards (both variants give finite values for identical, zero-size and degenerate boxes):

- ``SIZE_EPS``: widths and heights are clamped at 1e-4 (normalised units, about 1/16 of a pixel of a 640-px
  image) before any division, so zero-size and inverted boxes (xmax < xmin) never divide by 0.
- ``RATIO_EPS``: δ/w is clamped at 1e-3 before the log, ORT's constant. The paper's variant needs it too:
  identical boxes (and every Λ(m, m)) have δ = 0, whose log is −inf.
"""
from __future__ import annotations

import torch
from torch import Tensor

SIZE_EPS = 1e-4    # minimum width/height (normalised units) before dividing
RATIO_EPS = 1e-3   # minimum |δ|/w before the log, as in ORT's released code
VARIANTS = ("paper", "ort", "signed")


def _check_boxes(boxes: Tensor) -> None:
    if boxes.dim() < 2 or boxes.shape[-1] != 4:
        raise ValueError(f"boxes must have shape (..., N, 4) in normalised xyxy, got {tuple(boxes.shape)}")
    if not boxes.is_floating_point():
        raise ValueError(f"boxes must be a floating tensor, got {boxes.dtype}")
    if not torch.isfinite(boxes).all():
        raise ValueError("boxes contain NaN or inf")


def displacement(boxes: Tensor, variant: str = "paper") -> Tensor:
    """(unnumbered, Λ): the pairwise displacement Λ(m, n) of boxes (..., N, 4) normalised xyxy → (..., N, N, 4).

    Row m is the query box, column n the key box. ``variant`` is ``"paper"`` (the paper's unnumbered Λ as its
    text defines δw, δh), ``"ort"`` (ORT's released code) or ``"signed"`` (the paper's with signed offsets, this
    repository's extension); see the module docstring for all three and for the epsilons.
    """
    _check_boxes(boxes)
    if variant not in VARIANTS:
        raise ValueError(f"unknown displacement variant {variant!r}; choose one of {VARIANTS}")
    x0, y0, x1, y1 = boxes.unbind(-1)                          # each (..., N)
    if variant == "signed":
        return signed_displacement(boxes)
    if variant == "paper":
        w = (x1 - x0).clamp(min=SIZE_EPS)
        h = (y1 - y0).clamp(min=SIZE_EPS)
        dx = (x0.unsqueeze(-1) - x0.unsqueeze(-2)).abs()        # (..., N, N) |xmin_m - xmin_n|
        dy = (y0.unsqueeze(-1) - y0.unsqueeze(-2)).abs()
        w_m, h_m = w.unsqueeze(-1), h.unsqueeze(-1)             # (..., N, 1) row box
        w_n, h_n = w.unsqueeze(-2), h.unsqueeze(-2)             # (..., 1, N) column box
        size_w, size_h = w_n / w_m, h_n / h_m
    else:
        w = (x1 - x0 + 1.0).clamp(min=SIZE_EPS)
        h = (y1 - y0 + 1.0).clamp(min=SIZE_EPS)
        cx, cy = (x0 + x1) * 0.5, (y0 + y1) * 0.5
        dx = (cx.unsqueeze(-1) - cx.unsqueeze(-2)).abs()
        dy = (cy.unsqueeze(-1) - cy.unsqueeze(-2)).abs()
        w_m, h_m = w.unsqueeze(-1), h.unsqueeze(-1)
        w_n, h_n = w.unsqueeze(-2), h.unsqueeze(-2)
        size_w, size_h = w_m / w_n, h_m / h_n                   # as ORT's code computes them
    lam = torch.stack([
        torch.log((dx / w_m).clamp(min=RATIO_EPS)),
        torch.log((dy / h_m).clamp(min=RATIO_EPS)),
        torch.log(size_w),
        torch.log(size_h),
    ], dim=-1)                                                  # (..., N, N, 4)
    return lam


def signed_log(u: Tensor) -> Tensor:
    """slog(u) = sign(u) · log(1 + |u|): odd, monotone, 0 at 0."""
    return torch.sign(u) * torch.log1p(u.abs())


def signed_displacement(boxes: Tensor) -> Tensor:
    """Λ_signed (not in the paper; see the module docstring): boxes (..., N, 4) → (..., N, N, 4), whose first two
    components change sign when the key box is mirrored about the query box's left/top edge."""
    x0, y0, x1, y1 = boxes.unbind(-1)                          # each (..., N)
    w = (x1 - x0).clamp(min=SIZE_EPS)
    h = (y1 - y0).clamp(min=SIZE_EPS)
    dx = x0.unsqueeze(-2) - x0.unsqueeze(-1)                    # (..., N, N) xmin_n - xmin_m: > 0 when n is right of m
    dy = y0.unsqueeze(-2) - y0.unsqueeze(-1)                    # > 0 when n is below m (image y grows downwards)
    w_m, h_m = w.unsqueeze(-1), h.unsqueeze(-1)                 # (..., N, 1) row box
    w_n, h_n = w.unsqueeze(-2), h.unsqueeze(-2)                 # (..., 1, N) column box
    return torch.stack([signed_log(dx / w_m), signed_log(dy / h_m), torch.log(w_n / w_m), torch.log(h_n / h_m)],
                       dim=-1)                                  # (..., N, N, 4)


def sinusoidal_embedding(lam: Tensor, dim: int = 64, wave_len: float = 1000.0, scale: float = 100.0) -> Tensor:
    """f_em(Λ) of eq. 3: the sinusoidal embedding of the displacement, (..., 4) → (..., dim), as in ORT.

    Each of the 4 components, multiplied by ``scale`` (100), is expanded over dim/8 frequencies
    1 / wave_len^(i / (dim/8)), i = 0..dim/8-1; the output is [sin of all 4×dim/8 products, cos of them],
    the layout of ORT's released ``BoxRelationalEmbedding`` (64-d, wave length 1000, inputs ×100).
    """
    if lam.shape[-1] != 4:
        raise ValueError(f"Λ must end in 4 components, got shape {tuple(lam.shape)}")
    if dim % 8 != 0 or dim <= 0:
        raise ValueError(f"embedding dim must be a positive multiple of 8, got {dim}")
    n_freq = dim // 8
    exponent = torch.arange(n_freq, device=lam.device, dtype=lam.dtype) / n_freq
    inv_freq = 1.0 / torch.pow(torch.as_tensor(float(wave_len), dtype=lam.dtype, device=lam.device), exponent)
    angles = (scale * lam).unsqueeze(-1) * inv_freq               # (..., 4, dim/8)
    angles = angles.flatten(-2)                                   # (..., dim/2)
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)  # (..., dim)


def box_area(boxes: Tensor) -> Tensor:
    """Areas of boxes (..., 4) xyxy; inverted boxes have area 0."""
    return (boxes[..., 2] - boxes[..., 0]).clamp(min=0) * (boxes[..., 3] - boxes[..., 1]).clamp(min=0)


def box_centers(boxes: Tensor) -> Tensor:
    """Centres (..., 2) of boxes (..., 4) xyxy."""
    return torch.stack([(boxes[..., 0] + boxes[..., 2]) * 0.5, (boxes[..., 1] + boxes[..., 3]) * 0.5], dim=-1)

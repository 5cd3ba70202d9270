"""Worked examples for teaching: the paper's equations computed term by term in plain Python, beside the
vectorised library function that the model uses, so a reader can check one against the other."""
from __future__ import annotations

import math

import pandas as pd
import torch

from crt_core.geometry import RATIO_EPS, displacement


def displacement_worked_example(box_m: tuple[float, float, float, float],
                                box_n: tuple[float, float, float, float]) -> pd.DataFrame:
    """The unnumbered Λ for one pair of normalised xyxy boxes, term by term (the paper's text: δw = |xmin_m − xmin_n|,
    δh = |ymin_m − ymin_n|), next to :func:`crt_core.geometry.displacement` on the same pair."""
    (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = box_m, box_n
    w_m, h_m, w_n, h_n = ax1 - ax0, ay1 - ay0, bx1 - bx0, by1 - by0
    dw, dh = abs(ax0 - bx0), abs(ay0 - by0)
    by_hand = [math.log(max(dw / w_m, RATIO_EPS)), math.log(max(dh / h_m, RATIO_EPS)),
               math.log(w_n / w_m), math.log(h_n / h_m)]
    lam = displacement(torch.tensor([box_m, box_n], dtype=torch.float64))[0, 1].tolist()
    return pd.DataFrame({
        "term": ["log(δw / w_m)", "log(δh / h_m)", "log(w_n / w_m)", "log(h_n / h_m)"],
        "inputs": [f"δw={dw:.4f}, w_m={w_m:.4f}", f"δh={dh:.4f}, h_m={h_m:.4f}",
                   f"w_n={w_n:.4f}, w_m={w_m:.4f}", f"h_n={h_n:.4f}, h_m={h_m:.4f}"],
        "by hand": by_hand,
        "geometry.displacement": lam,
    })

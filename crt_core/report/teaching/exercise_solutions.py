"""The teacher's solutions to the notebooks' exercises (:mod:`crt_core.report.teaching.exercises`), one function each.

Each takes the notebook's own objects by keyword and returns the answer the exercise asks for. The notebooks call
them only when solutions are shown (``solutions = True``, or ``$CRT_SOLUTIONS=1`` as the tests run them), so the
executed copies of the main job leave every exercise open. The key is ``"<notebook number>.<short name>"``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from crt_core.evaluation.error_categories import CORRECT, PRIORITY
from crt_core.geometry import displacement, sinusoidal_embedding
from crt_core.models.attention import geometric_weights
from crt_core.models.base import ROLE_TARGET


def test_instructions(test: Iterable[Any]) -> int:
    """01: the test split's instructions, counted from its scenes (each object carries several)."""
    return sum(len(obj.instructions) for scene in test for obj in scene.objects)


def context_direction(runs: Any) -> str:
    """04: "up" or "down", the sign of (f) − (g) in mean CIDEr-D over the per-run rows (context removed)."""
    change = context_change(runs)
    return "up" if change >= 0.05 else ("down" if change <= -0.05 else "no change")


def context_change(runs: Any) -> float:
    """04: mean CIDEr-D of condition (f) minus that of (g), from the per-run rows."""
    per = runs.groupby("condition")["CIDEr-D"].mean()
    return float(per["f"] - per["g"])


def label_row(row: Any) -> str:
    """06: a sheet row's main cause: its first category marked 1 in the paper's priority order, else "correct"."""
    marked = [c for c in PRIORITY if str(row[c]).strip() == "1"]
    return marked[0] if marked else CORRECT


def paired_t(wide: Any, arm: str, base: str) -> float:
    """07: the paired t statistic t = mean(d) / (sd(d) / sqrt(n)) of the per-seed differences d = arm - base
    (``wide``: one row per seed, one column per training set), the sample standard deviation (n - 1)."""
    d = [float(a) - float(b) for a, b in zip(wide[arm], wide[base])]
    n = len(d)
    mean = sum(d) / n
    sd = (sum((x - mean) ** 2 for x in d) / (n - 1)) ** 0.5
    return mean / (sd / n ** 0.5)


def ort_size_terms(boxes: Any) -> str:
    """02: "smaller" or "larger", the largest |log size ratio| of Λ's size terms once ORT adds 1 to every
    normalised width and height, against the paper's, by hand from the boxes (R, 4) normalised xyxy."""
    widths = [float(x1 - x0) for x0, _, x1, _ in boxes.tolist()]
    heights = [float(y1 - y0) for _, y0, _, y1 in boxes.tolist()]

    def largest(sizes: list[float], plus: float) -> float:
        return max(abs(math.log((a + plus) / (b + plus))) for a in sizes for b in sizes)

    paper, ort = (max(largest(widths, plus), largest(heights, plus)) for plus in (0.0, 1.0))
    return "smaller" if ort < paper else ("larger" if ort > paper else "the same")


def ort_omega_change(boxes: Any, w_g: Any, geo_dim: int) -> float:
    """02: the largest |ω_G(ORT's Λ) − ω_G(the paper's Λ)| over head 1's pairs of encoder layer 1, eq. (3) with
    the same W_G (``w_g``, the layer's ``attn.w_g``) on the boxes (R, 4)."""
    heads = [geometric_weights(sinusoidal_embedding(displacement(boxes, variant=v), dim=geo_dim)[None], w_g)[0]
             for v in ("ort", "paper")]                                              # each (H, R, R)
    return float((heads[0] - heads[1])[0].abs().max().detach())


def target_token(attention: Any) -> str:
    """05: the token whose cross-attention puts the most weight on the target region (role 1), from the weights
    (T, R) and the regions' roles of a :class:`crt_core.report.figures.attention_viz.TokenAttention`."""
    on_target = [sum(w for w, role in zip(row, attention.roles) if role == ROLE_TARGET)
                 for row in attention.weights.tolist()]
    return attention.tokens[on_target.index(max(on_target))]


def bleu_by_hand(worked: Any) -> float:
    """03: sentence BLEU-4 = BP · exp(¼ Σ_n log p_n) from the worked table's clipped matches and candidate n-grams
    (plus pycocoevalcap's 1e-15 and 1e-9, so a zero match is not log 0)."""
    p_n = [(r["clipped matches"] + 1e-15) / (r["candidate n-grams"] + 1e-9) for r in worked["rows"]]
    return worked["BP"] * math.exp(sum(math.log(p) for p in p_n) / 4)


def read_destination(sentence: str) -> str:
    """03: the bin a reader takes from an instruction: top/upper or bottom/lower with left or right ("tl", "tr",
    "bl", "br"); "none" when it names no bin."""
    words = sentence.lower().replace("-", " ").split()
    vertical = "t" if {"top", "upper"} & set(words) else "b" if {"bottom", "lower"} & set(words) else ""
    horizontal = "l" if "left" in words else "r" if "right" in words else ""
    return vertical + horizontal if vertical and horizontal else "none"


def table_cell(runs: Any) -> float:
    """08: the CRT (g) row's CIDEr-D in Table II, recomputed: the mean over its finished runs, to one decimal."""
    crt = runs[(runs["method"] == "crt") & (runs["condition"] == "g")]
    return round(float(crt["CIDEr-D"].mean()), 1)


SOLUTIONS: dict[str, Callable[..., Any]] = {
    "02.ort_size_terms": ort_size_terms,
    "02.ort_omega_change": ort_omega_change,
    "05.target_token": target_token,
    "01.test_instructions": test_instructions,
    "03.bleu_by_hand": bleu_by_hand,
    "03.read_destination": read_destination,
    "08.table_cell": table_cell,
    "07.paired_t": paired_t,
    "04.context_direction": context_direction,
    "04.context_change": context_change,
    "06.label_row": label_row,
}

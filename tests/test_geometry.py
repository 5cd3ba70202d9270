"""Λ (unnumbered, Λ) against hand-computed values, finiteness on degenerate boxes, and the embedding f_em (of eq. 3)."""
import math

import pytest
import torch

from crt_core.geometry import RATIO_EPS, displacement, sinusoidal_embedding

A = [0.1, 0.2, 0.3, 0.6]   # w 0.2, h 0.4, centre (0.2, 0.4)
B = [0.4, 0.1, 0.5, 0.3]   # w 0.1, h 0.2, centre (0.45, 0.2)
L = math.log


def test_paper_variant_hand_computed():
    lam = displacement(torch.tensor([A, B], dtype=torch.float64))
    assert lam.shape == (2, 2, 4)
    expected_ab = [L(0.3 / 0.2), L(0.1 / 0.4), L(0.1 / 0.2), L(0.2 / 0.4)]
    expected_ba = [L(0.3 / 0.1), L(0.1 / 0.2), L(0.2 / 0.1), L(0.4 / 0.2)]
    torch.testing.assert_close(lam[0, 1], torch.tensor(expected_ab, dtype=torch.float64))
    torch.testing.assert_close(lam[1, 0], torch.tensor(expected_ba, dtype=torch.float64))
    # a box against itself: δ = 0 is clamped at RATIO_EPS before the log, sizes ratio 1
    torch.testing.assert_close(lam[0, 0], torch.tensor([L(RATIO_EPS), L(RATIO_EPS), 0.0, 0.0], dtype=torch.float64))


def test_ort_variant_hand_computed():
    lam = displacement(torch.tensor([A, B], dtype=torch.float64), variant="ort")
    wa, ha, wb, hb = 1.2, 1.4, 1.1, 1.2           # +1 on widths and heights
    expected_ab = [L(0.25 / wa), L(0.2 / ha), L(wa / wb), L(ha / hb)]
    expected_ba = [L(0.25 / wb), L(0.2 / hb), L(wb / wa), L(hb / ha)]
    torch.testing.assert_close(lam[0, 1], torch.tensor(expected_ab, dtype=torch.float64))
    torch.testing.assert_close(lam[1, 0], torch.tensor(expected_ba, dtype=torch.float64))


@pytest.mark.parametrize("variant", ["paper", "ort"])
def test_degenerate_boxes_are_finite(variant):
    boxes = torch.tensor([
        [[0.2, 0.2, 0.4, 0.4], [0.2, 0.2, 0.4, 0.4],       # identical
         [0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0],       # zero-size, all-zero padding
         [0.7, 0.7, 0.6, 0.6]]])                           # inverted (degenerate)
    lam = displacement(boxes, variant=variant)
    assert lam.shape == (1, 5, 5, 4)
    assert torch.isfinite(lam).all()
    emb = sinusoidal_embedding(lam)
    assert torch.isfinite(emb).all()
    # identical boxes are indistinguishable: same rows and columns
    torch.testing.assert_close(lam[0, 0], lam[0, 1])


def test_batched_shapes_and_bad_input():
    boxes = torch.rand(3, 2, 7, 4)
    assert displacement(boxes).shape == (3, 2, 7, 7, 4)
    with pytest.raises(ValueError, match="shape"):
        displacement(torch.rand(5, 3))
    with pytest.raises(ValueError, match="variant"):
        displacement(torch.rand(5, 4), variant="xyz")
    with pytest.raises(ValueError, match="NaN"):
        displacement(torch.tensor([[0.1, float("nan"), 0.2, 0.3]]))


def test_sinusoidal_embedding_values():
    lam = torch.tensor([[0.01, 0.0, -0.02, 1.0]], dtype=torch.float64)
    emb = sinusoidal_embedding(lam, dim=64, wave_len=1000, scale=100)
    assert emb.shape == (1, 64)
    # layout: [sin(component j, frequency i) at j*8+i for 4×8, then cos in the same order]
    torch.testing.assert_close(emb[0, 0], torch.tensor(math.sin(1.0), dtype=torch.float64))
    torch.testing.assert_close(emb[0, 32], torch.tensor(math.cos(1.0), dtype=torch.float64))
    torch.testing.assert_close(emb[0, 1], torch.tensor(math.sin(1.0 / 1000 ** (1 / 8)), dtype=torch.float64))
    torch.testing.assert_close(emb[0, 8], torch.tensor(0.0, dtype=torch.float64))
    torch.testing.assert_close(emb[0, 40], torch.tensor(1.0, dtype=torch.float64))
    torch.testing.assert_close(emb[0, 16 + 3], torch.tensor(math.sin(-2.0 / 1000 ** (3 / 8)), dtype=torch.float64))
    torch.testing.assert_close(emb[0, 32 + 24 + 7], torch.tensor(math.cos(100.0 / 1000 ** (7 / 8)),
                                                                 dtype=torch.float64))
    assert sinusoidal_embedding(torch.zeros(2, 3, 3, 4), dim=16).shape == (2, 3, 3, 16)
    with pytest.raises(ValueError):
        sinusoidal_embedding(torch.zeros(2, 4), dim=12)


# ---- the signed displacement (not in the paper): left and right differ ------------------------------------------
# dyadic coordinates, so that the mirror images are exact in floating point
TARGET = [0.375, 0.375, 0.5, 0.5]
LEFT = [0.125, 0.4375, 0.25, 0.5625]    # a neighbour to the target's left ...
RIGHT = [0.625, 0.4375, 0.75, 0.5625]   # ... and its mirror image about the target's left edge: |δx| = 0.25 both


def test_the_papers_displacement_cannot_tell_a_left_neighbour_from_its_mirror_image():
    left = displacement(torch.tensor([TARGET, LEFT], dtype=torch.float64))
    right = displacement(torch.tensor([TARGET, RIGHT], dtype=torch.float64))
    assert torch.equal(left, right)                                   # every entry, both directions of the pair


def test_the_signed_displacement_tells_them_apart_by_the_sign_only():
    left = displacement(torch.tensor([TARGET, LEFT], dtype=torch.float64), variant="signed")
    right = displacement(torch.tensor([TARGET, RIGHT], dtype=torch.float64), variant="signed")
    assert left[0, 1, 0] < 0 < right[0, 1, 0]                         # the neighbour is left (−) / right (+)
    assert left[0, 1, 0] == pytest.approx(-right[0, 1, 0].item())
    assert torch.equal(left[0, 1, 1:], right[0, 1, 1:])              # same vertical offset and sizes
    assert left[0, 1, 1] > 0                                          # the neighbour's top edge is lower (y down)
    assert left[0, 1, 0] == pytest.approx(-math.log1p(0.25 / 0.125))    # slog(δx / w_m) by hand
    assert torch.equal(left[0, 0], torch.zeros(4, dtype=torch.float64))   # Λ(m, m) = 0: finite, no epsilon
    deg = displacement(torch.tensor([[0.1, 0.1, 0.1, 0.1], [0.3, 0.2, 0.2, 0.1]]), variant="signed")
    assert torch.isfinite(deg).all()

"""The linear probe: balanced accuracy, a separable signal found, a signal that is not there left at chance."""
import pytest
import torch

from crt_core.experiments.encoder_probe import balanced_accuracy, linear_probe


def test_balanced_accuracy_is_the_mean_recall_per_class():
    gold = torch.tensor([0, 0, 0, 1])
    assert balanced_accuracy(torch.tensor([0, 0, 0, 0]), gold, 2) == 50.0       # always the common class
    assert balanced_accuracy(torch.tensor([0, 0, 1, 1]), gold, 2) == pytest.approx((2 / 3 + 1) / 2 * 100)
    unseen = torch.tensor([0, 1, -1])                            # a test class the probe never saw
    assert balanced_accuracy(torch.tensor([0, 1, 0]), unseen, 2) == pytest.approx(200 / 3)


def test_a_linear_signal_is_found_and_noise_is_at_chance():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(400, 8, generator=g)
    y = (x[:, 2] > 0).tolist()                                   # the label lives in one direction
    found = linear_probe(x[:300], y[:300], x[300:], y[300:])
    assert found["balanced_accuracy"] > 90 and found["classes"] == 2 and found["chance"] == 50.0
    noise = torch.randint(0, 2, (400,), generator=g).bool().tolist()
    blind = linear_probe(x[:300], noise[:300], x[300:], noise[300:])
    assert 35 < blind["balanced_accuracy"] < 65


def test_one_class_or_mismatched_labels_are_refused():
    x = torch.zeros(4, 2)
    with pytest.raises(ValueError, match="at least two"):
        linear_probe(x, [True] * 4, x, [True] * 4)
    with pytest.raises(ValueError, match="labels"):
        linear_probe(x, [True, False, True], x, [True] * 4)

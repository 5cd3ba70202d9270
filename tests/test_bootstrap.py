"""The paired image bootstrap: its point estimate is the plain difference, and its interval behaves."""
import numpy as np
import pytest

from crt_core.evaluation.bootstrap import image_of, paired_image_bootstrap


def test_point_estimate_is_the_difference_of_means_and_identical_systems_give_zero():
    a = {f"{i}.png#{j}": float((i + j) % 2) for i in range(10) for j in range(3)}
    b = {k: 0.0 for k in a}
    out = paired_image_bootstrap(a, b)
    assert out["diff"] == pytest.approx(np.mean(list(a.values())))
    assert out["n_images"] == 10 and out["n_samples"] == 30
    same = paired_image_bootstrap(a, a)
    assert same["diff"] == same["low"] == same["high"] == 0.0


def test_a_clear_gain_excludes_zero_and_noise_does_not():
    rng = np.random.default_rng(0)
    keys = [f"{i}.png#{j}" for i in range(20) for j in range(20)]
    better = {k: 1.0 for k in keys}
    worse = {k: 0.0 for k in keys}
    assert paired_image_bootstrap(better, worse)["low"] > 0
    noise_a = {k: float(rng.random() < 0.5) for k in keys}
    noise_b = {k: float(rng.random() < 0.5) for k in keys}
    out = paired_image_bootstrap(noise_a, noise_b)
    assert out["low"] < 0 < out["high"]


def test_keys_and_errors():
    assert image_of("12.png#3") == "12.png"
    with pytest.raises(ValueError, match="share no sample key"):
        paired_image_bootstrap({"1.png#0": 1.0}, {"2.png#0": 1.0})

"""Filter step and impulse responses against their closed forms; the tare acceptance rule."""

import math

import numpy as np
import pytest

from tactic.hardware.filters import FilterConfig, MedianLowPass
from tactic.hardware.tare import TareConfig, tare_window


def _run(f, x):
    return np.array([f(np.array([v]))[0] for v in x])


@pytest.mark.parametrize("cutoff", [5.0, 20.0, 100.0])
def test_lowpass_step_and_impulse_are_the_first_order_responses(cutoff):
    cfg = FilterConfig(median_window=1, cutoff_hz=cutoff, rate_hz=800.0)
    a = 1 - math.exp(-2 * math.pi * cutoff / 800.0)
    k = np.arange(200)
    step = _run(MedianLowPass(1, cfg), np.r_[0.0, np.ones(200)])[1:]
    np.testing.assert_allclose(step, 1 - (1 - a) ** (k + 1), atol=1e-12)
    imp = _run(MedianLowPass(1, cfg), np.r_[0.0, 1.0, np.zeros(199)])[1:]
    np.testing.assert_allclose(imp, a * (1 - a) ** k, atol=1e-12)
    # time constant: 63.2 % after tau = 1 / (2 pi f_c), to within a sample
    n63 = int(np.argmax(step >= 1 - math.exp(-1)))
    assert abs(n63 + 1 - 800.0 / (2 * math.pi * cutoff)) <= 1.0


@pytest.mark.parametrize("window", [3, 5, 7])
def test_median_delays_a_step_by_half_a_window_and_removes_an_impulse(window):
    cfg = FilterConfig(median_window=window, cutoff_hz=20.0, rate_hz=800.0)
    a, d = cfg.alpha, window // 2
    x = np.r_[np.zeros(window), np.ones(100)]
    y = _run(MedianLowPass(1, cfg), x)[window:]
    k = np.arange(100)
    want = np.where(k < d, 0.0, 1 - (1 - a) ** (k - d + 1))
    np.testing.assert_allclose(y, want, atol=1e-12)
    # a lone spike of (window // 2) samples never passes the median
    spike = np.r_[np.zeros(window), np.full(d, 50.0), np.zeros(50)]
    assert np.all(_run(MedianLowPass(1, cfg), spike) == 0.0)


def test_filter_is_per_channel():
    f = MedianLowPass(2, FilterConfig(median_window=1, cutoff_hz=20.0))
    f(np.zeros(2))
    y = f(np.array([1.0, 0.0]))
    assert y[0] > 0 and y[1] == 0


def test_bad_config_refused():
    with pytest.raises(ValueError, match="median_window"):
        MedianLowPass(1, FilterConfig(median_window=0))


def test_tare_accepts_strictly_below_the_variance_threshold():
    cfg = TareConfig(max_variance=9.0)
    # two-level windows with exact variances: var of {m - s, m + s} (equal halves) is s^2
    w = np.stack([200 + np.tile([-s, s], 50) for s in (2.0, 2.999, 3.0, 3.5)], axis=1)
    r = tare_window(w, cfg)
    np.testing.assert_allclose(r.variance, [4.0, 2.999**2, 9.0, 12.25])
    assert r.accepted.tolist() == [True, True, False, False]
    np.testing.assert_allclose(r.offset, 200.0)
    assert r.samples == 100


def test_tare_needs_two_samples():
    with pytest.raises(ValueError, match="W >= 2"):
        tare_window(np.zeros((1, 3)), TareConfig())

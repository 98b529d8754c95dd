"""The skin driver's filter: a running median, then a first-order low-pass, per channel.

Runs at the boards' packet rate (800 Hz) on tared forces. The median removes isolated
spikes (a WiFi-corrupted or mistimed ADC sample) without smearing a real press; the low-pass
removes the FSR's and the ADC's broadband noise above the control bandwidth.

Defaults (:class:`FilterConfig`), for 800 Hz samples and 40 Hz control:

- ``median_window = 5`` (6.25 ms): rejects bursts of up to 2 outlying samples; its delay on
  a step is 2 samples (2.5 ms).
- ``cutoff_hz = 20``: the 40 Hz controller's Nyquist frequency, so what it cannot resolve is
  attenuated, while the low-pass' time constant 1 / (2 pi 20 Hz) = 8.0 ms stays a third of
  a control period; together with the median the step response reaches 63 % in ~10 ms.

The low-pass is ``y_k = y_{k-1} + alpha (m_k - y_{k-1})`` with ``alpha = 1 - exp(-2 pi f_c
/ f_s)`` (the exact discretisation of ``tau dy/dt = m - y`` for a held input), started at
the first median ``y_0 = m_0``.

Examples:
    >>> f = MedianLowPass(1, FilterConfig(median_window=1, cutoff_hz=20.0, rate_hz=800.0))
    >>> round(f.alpha, 4)
    0.1454
    >>> [round(float(f(np.array([x]))[0]), 4) for x in (0.0, 1.0, 1.0)]
    [0.0, 0.1454, 0.2696]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class FilterConfig:
    """Median + low-pass parameters (see the module docstring for why these defaults)."""

    median_window: int = 5  # samples (6.25 ms at 800 Hz); 1 disables the median
    cutoff_hz: float = 20.0  # Hz, low-pass corner f_c; inf disables the low-pass
    rate_hz: float = 800.0  # Hz, f_s: the boards' packet rate

    @property
    def alpha(self) -> float:
        """Low-pass gain per sample, ``1 - exp(-2 pi f_c / f_s)``."""
        return 1.0 - math.exp(-2 * math.pi * self.cutoff_hz / self.rate_hz)


class MedianLowPass:
    """Running median over ``median_window`` samples then a first-order low-pass.

    Args:
        n: channels.
        cfg: window, corner and sample rate.
    """

    def __init__(self, n: int, cfg: FilterConfig | None = None) -> None:
        self.cfg = cfg = cfg or FilterConfig()
        if cfg.median_window < 1 or not cfg.cutoff_hz > 0 or not cfg.rate_hz > 0:
            raise ValueError(f"need median_window >= 1, cutoff_hz > 0, rate_hz > 0: {cfg}")
        self.n, self.alpha = n, cfg.alpha
        self.reset()

    def reset(self) -> None:
        self._buf = np.zeros((self.cfg.median_window, self.n))
        self._i = self._filled = 0
        self._y: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """One sample (n,) in, the filtered (n,) out (a view; copy to keep it)."""
        w = self.cfg.median_window
        if w > 1:
            self._buf[self._i] = x
            self._i = (self._i + 1) % w
            self._filled = min(self._filled + 1, w)
            m = np.median(self._buf[: self._filled], axis=0)
        else:
            m = np.asarray(x, dtype=np.float64)
        if self._y is None:
            self._y = m.astype(np.float64, copy=True)
        else:
            self._y += self.alpha * (m - self._y)
        return self._y


__all__ = ["FilterConfig", "MedianLowPass"]

"""Taring: each channel's no-contact offset from a recent window of raw readings, accepted
only when the window is still.

Rule (paper App. "Sensor readings and preprocessing"): for channel c with window readings
``r_c`` (W,), the tare is accepted when ``var(r_c) < max_variance``; its offset is then
``mean(r_c)``. A rejected channel keeps its previous offset and is reported, so that a
hand resting on a pad (a slowly varying load) is not silently zeroed.

Default threshold: 9 counts^2 (std 3 counts, ~0.09 N with the nominal 0.0285 N/count). An
unloaded FSR stage shows ~1 count of ADC noise, while a touch or vibration moves a reading
by tens of counts; 3 counts leaves room for the noise of a 12-bit ADC on a WiFi board's
supply without accepting a drifting load.

Examples:
    >>> import numpy as np
    >>> w = np.stack([np.full(8, 200.0), np.arange(8.0) * 10], axis=1)  # still, then moving
    >>> r = tare_window(w, TareConfig())
    >>> r.accepted.tolist(), r.offset.tolist()[0]
    ([True, False], 200.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TareConfig:
    window_s: float = 0.5  # s, the recent window the offset is estimated from (400 samples)
    max_variance: float = 9.0  # counts^2, accept below (see the module docstring)


@dataclass
class TareResult:
    """One tare of one board's channels.

    Attributes:
        offset: (n,) window means, counts (applied where accepted).
        variance: (n,) window variances, counts^2.
        accepted: (n,) bool.
        samples: W, window length used.
    """

    offset: np.ndarray
    variance: np.ndarray
    accepted: np.ndarray
    samples: int


def tare_window(window: np.ndarray, cfg: TareConfig) -> TareResult:
    """Apply the acceptance rule to a (W, n) window of raw readings.

    Raises:
        ValueError: fewer than 2 samples (no variance can be estimated).
    """
    window = np.asarray(window, dtype=np.float64)
    if window.ndim != 2 or window.shape[0] < 2:
        raise ValueError(f"need a (W >= 2, n) window of raw readings, got {window.shape}")
    var = window.var(axis=0)
    return TareResult(window.mean(axis=0), var, var < cfg.max_variance, window.shape[0])


__all__ = ["TareConfig", "TareResult", "tare_window"]

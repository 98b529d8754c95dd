"""Per-pad linear force calibration, raw ADC counts -> Newtons, and its least-squares fit.

Model: ``force_k = gain_k * raw_k + bias_k`` for pad k. The fit takes paired recordings of
one pad's raw reading and a reference force sensor's normal force (the paper's ATI Nano25)
while loads of several magnitudes are applied, and solves ordinary least squares on
``[raw, 1]`` per pad. After a tare (:mod:`tactic.hardware.tare`) the driver uses the gain
only, ``force = gain * (raw - tare_offset)``: the tare replaces the bias, which drifts.

Examples:
    >>> import numpy as np
    >>> raw = np.array([200.0, 1200.0, 2200.0]); f = 0.03 * raw - 6.0
    >>> cal, rep = fit_calibration(np.zeros(3, int), raw, f, n_pads=1)
    >>> round(float(cal.gain[0]), 6), round(float(cal.bias[0]), 6), rep["pads"][0]["n"]
    (0.03, -6.0, 3)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactic.hardware.wiring import DATA_DIR

NOMINAL_CALIBRATION = DATA_DIR / "kinova22_calibration_nominal.json"


@dataclass
class Calibration:
    """Linear calibration of every pad.

    Attributes:
        gain: (N_s,) N per ADC count.
        bias: (N_s,) N, the force at raw = 0 (used only before a tare).
        measured: False for the shipped nominal file.
        skin: layout name.
        path: file it was read from.
    """

    gain: np.ndarray
    bias: np.ndarray
    measured: bool = True
    skin: str = "kinova-22"
    path: str = ""

    @property
    def n(self) -> int:
        return len(self.gain)

    def zero(self) -> np.ndarray:
        """(N_s,) raw counts of zero force, ``-bias / gain`` (the offset before any tare)."""
        return -self.bias / self.gain

    def force(self, raw: np.ndarray) -> np.ndarray:
        """(..., N_s) N from (..., N_s) counts."""
        return self.gain * raw + self.bias

    def raw(self, force: np.ndarray) -> np.ndarray:
        """The inverse: (..., N_s) counts producing (..., N_s) N (the board simulator's)."""
        return (force - self.bias) / self.gain

    def save(self, path: str | Path, report: dict | None = None) -> None:
        obj = {
            "skin": self.skin,
            "description": "per-pad linear calibration force = gain * raw + bias "
            "(gain N/count, bias N), fitted by `tactic skin calibrate`",
            "measured": self.measured,
            "gain": [float(x) for x in self.gain],
            "bias": [float(x) for x in self.bias],
        }
        if report is not None:
            obj["fit"] = report
        Path(path).write_text(json.dumps(obj, indent=1) + "\n")


def load_calibration(path: str | Path | None = None) -> Calibration:
    """Read a calibration file (default: the shipped nominal one).

    Raises:
        ValueError: gain and bias of different lengths, or a gain that is not positive.
    """
    path = Path(path) if path is not None else NOMINAL_CALIBRATION
    spec = json.loads(path.read_text())
    gain = np.asarray(spec["gain"], dtype=np.float64)
    bias = np.asarray(spec["bias"], dtype=np.float64)
    if gain.shape != bias.shape or gain.ndim != 1:
        raise ValueError(f"{path}: gain {gain.shape} and bias {bias.shape} must be (N_s,) each")
    if not np.all(gain > 0):
        raise ValueError(f"{path}: every gain must be positive (pads {np.flatnonzero(gain <= 0)})")
    return Calibration(
        gain, bias, bool(spec.get("measured", True)), spec.get("skin", ""), str(path)
    )


def fit_calibration(
    pad: np.ndarray, raw: np.ndarray, force: np.ndarray, n_pads: int
) -> tuple[Calibration, dict]:
    """Least-squares fit of every pad's line from paired samples.

    Args:
        pad: (M,) int, the pad loaded in each sample.
        raw: (M,) its raw reading, counts.
        force: (M,) the reference sensor's normal force, N.
        n_pads: N_s.

    Returns:
        The calibration and a report: per pad ``n``, ``gain``, ``bias``, ``rms`` and
        ``max_abs`` residual (N), ``r2``; and the worst pad's RMS.

    Raises:
        ValueError: a pad with fewer than 2 samples or a single raw value (the line is then
            undetermined), or a fitted gain that is not positive (wiring or sign error).
    """
    pad, raw, force = np.asarray(pad), np.asarray(raw, float), np.asarray(force, float)
    if not (pad.shape == raw.shape == force.shape and pad.ndim == 1):
        raise ValueError(f"pad {pad.shape}, raw {raw.shape}, force {force.shape}: need (M,) each")
    gain, bias, rows = np.zeros(n_pads), np.zeros(n_pads), []
    for k in range(n_pads):
        sel = pad == k
        x, y = raw[sel], force[sel]
        if sel.sum() < 2 or np.ptp(x) == 0:
            raise ValueError(
                f"pad {k}: {int(sel.sum())} samples with distinct raw values; "
                "record loads of at least two magnitudes on every pad"
            )
        A = np.column_stack([x, np.ones_like(x)])
        (g, b), *_ = np.linalg.lstsq(A, y, rcond=None)
        if g <= 0:
            raise ValueError(
                f"pad {k}: fitted gain {g:.4g} N/count is not positive; check that "
                "the recording pairs the right pad with the reference"
            )
        res = y - (g * x + b)
        ss = float(((y - y.mean()) ** 2).sum())
        gain[k], bias[k] = g, b
        rows.append(
            {
                "pad": k,
                "n": int(sel.sum()),
                "gain": float(g),
                "bias": float(b),
                "rms": float(np.sqrt((res**2).mean())),
                "max_abs": float(np.abs(res).max()),
                "r2": 1.0 - float((res**2).sum()) / ss if ss > 0 else 1.0,
            }
        )
    report = {"pads": rows, "worst_rms": max(r["rms"] for r in rows)}
    return Calibration(gain, bias, measured=True), report


def synthetic_recording(
    truth: Calibration, loads_n: int = 40, f_max: float = 30.0, noise: float = 0.2, seed: int = 0
) -> dict[str, np.ndarray]:
    """Paired samples from a known calibration ``truth`` (tests and a dry run of the
    procedure): each pad pressed ``loads_n`` times with forces uniform in [0, f_max] N, the
    reference read with Gaussian noise ``noise`` N. Returns ``pad``, ``raw``, ``force`` (M,)."""
    rng = np.random.default_rng(seed)
    pad = np.repeat(np.arange(truth.n), loads_n)
    f = rng.uniform(0.0, f_max, pad.size)
    raw = np.rint((f - truth.bias[pad]) / truth.gain[pad])
    return {"pad": pad, "raw": raw, "force": f + rng.normal(0.0, noise, pad.size)}


def plot_calibration(
    pad: np.ndarray, raw: np.ndarray, force: np.ndarray, cal: Calibration, path: str | Path
) -> None:
    """Scatter of the samples and the fitted line per pad, residuals below (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = cal.n
    cols = min(n, 6)
    rows = -(-n // cols)
    fig, ax = plt.subplots(2 * rows, cols, figsize=(2.4 * cols, 3.6 * rows), squeeze=False)
    for k in range(n):
        r, c = divmod(k, cols)
        sel = pad == k
        x, y = raw[sel], force[sel]
        xs = np.linspace(x.min(), x.max(), 2) if sel.any() else np.zeros(2)
        top, bot = ax[2 * r, c], ax[2 * r + 1, c]
        top.plot(x, y, ".", ms=3)
        top.plot(xs, cal.gain[k] * xs + cal.bias[k], "r-", lw=1)
        top.set_title(f"pad {k}", fontsize=8)
        bot.plot(x, y - cal.force(np.full((len(x), n), x[:, None]))[:, k], ".", ms=2)
        bot.axhline(0, color="k", lw=0.5)
        for a in (top, bot):
            a.tick_params(labelsize=6)
    for k in range(n, rows * cols):
        r, c = divmod(k, cols)
        ax[2 * r, c].axis("off")
        ax[2 * r + 1, c].axis("off")
    ax[0, 0].set_ylabel("force (N)", fontsize=7)
    ax[1, 0].set_ylabel("residual (N)", fontsize=7)
    fig.supxlabel("raw (ADC counts)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = [
    "NOMINAL_CALIBRATION",
    "Calibration",
    "fit_calibration",
    "load_calibration",
    "plot_calibration",
    "synthetic_recording",
]

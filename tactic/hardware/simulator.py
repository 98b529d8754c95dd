"""Board simulator: the packets of the skin's boards, from a force trace, on loopback.

Each simulated board samples the trace at its packet rate (linear interpolation, the trace
looped when shorter than the run), turns its taxels' forces into raw counts with the inverse
of a calibration (:meth:`Calibration.raw`), adds what a real board adds, and sends one
:mod:`~tactic.hardware.packets` datagram per sample:

- ``noise_counts``: white ADC noise, counts (std);
- ``drift_counts_per_s``: a slow offset drift of every channel, counts/s;
- ``loss``: probability a packet is never sent (WiFi loss);
- ``reorder``: probability a packet is held back and sent after the board's next one;
- ``battery_start_mv`` -> ``battery_end_mv``: a linear battery discharge over the run;
- ``dead``: (board, channel) pairs that read ``dead_value`` counts whatever the load.

Unwired channels read the calibration's zero plus noise. Timestamps are the host's
``time.monotonic_ns() // 1000`` at send time, so the driver can measure latency.

Examples:
    >>> sim = BoardSimulator(synthetic_trace(1.0, seed=0), SimConfig(noise_counts=0))
    >>> packets = sim.datagrams(0)
    >>> len(packets), len(packets[0])
    (4, 32)
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tactic.hardware.calibration import Calibration, load_calibration
from tactic.hardware.driver import DEFAULT_PORT
from tactic.hardware.packets import encode_array
from tactic.hardware.wiring import Wiring, load_wiring

log = logging.getLogger(__name__)


@dataclass
class ForceTrace:
    """Taxel forces over time: ``forces`` (T, N_s) N sampled at ``rate_hz``."""

    forces: np.ndarray
    rate_hz: float
    source: str = ""

    @property
    def duration_s(self) -> float:
        return len(self.forces) / self.rate_hz

    def at(self, t: float) -> np.ndarray:
        """(N_s,) N at time ``t`` s (linear interpolation, looped)."""
        T = len(self.forces)
        x = (t * self.rate_hz) % T
        i = int(x)
        a = x - i
        return (1 - a) * self.forces[i] + a * self.forces[(i + 1) % T]


def synthetic_trace(
    seconds: float,
    n_taxels: int = 22,
    rate_hz: float = 100.0,
    seed: int = 0,
    f_max: float = 20.0,
    presses_per_s: float = 2.0,
) -> ForceTrace:
    """Random presses: a raised-cosine force pulse (peak uniform in [2, f_max] N, 0.2-1 s
    long) on a random taxel, ``presses_per_s`` on average, overlapping freely."""
    rng = np.random.default_rng(seed)
    T = max(2, round(seconds * rate_hz))
    f = np.zeros((T, n_taxels))
    t = np.arange(T) / rate_hz
    for _ in range(rng.poisson(presses_per_s * seconds)):
        k, t0 = rng.integers(n_taxels), rng.uniform(0, seconds)
        dur, peak = rng.uniform(0.2, 1.0), rng.uniform(2.0, f_max)
        u = (t - t0) / dur
        inside = (u >= 0) & (u <= 1)
        f[inside, k] += peak * 0.5 * (1 - np.cos(2 * np.pi * u[inside]))
    return ForceTrace(f, rate_hz, f"synthetic(seconds={seconds}, seed={seed})")


def dataset_trace(root: str | Path, episode: int | str = 0) -> ForceTrace:
    """The taxel forces of one stored episode (``keys.TACTILE``, at the dataset's rate).

    Raises:
        ValueError: the dataset's skin is not the hardware's (e.g. the 168-pad ``sim`` skin
            of the redesigned Maze): the board wiring has no channel for its taxels.
    """
    from tactic import keys
    from tactic.data.storage import EpisodeStore

    store = EpisodeStore(root)
    skin = store.meta.get("robot", {}).get("skin") or store.meta.get("taxel_layout", {}).get("name")
    n = store.meta["robot"]["n_taxels"]
    wired = load_wiring().n_taxels
    if n != wired:
        raise ValueError(
            f"dataset {root} has the {n}-taxel skin {skin!r}; the boards are wired for "
            f"{wired} taxels (kinova-22): use a dataset of a kinova-22 task (maze-v0) or a "
            "synthetic trace"
        )
    i = store.names.index(episode) if isinstance(episode, str) else int(episode)
    forces = store[i].get(keys.TACTILE).numpy().astype(np.float64)
    return ForceTrace(forces, float(store.meta["control"]["rate_hz"]), f"{root}:{store.names[i]}")


@dataclass
class SimConfig:
    """What the simulated boards send and what goes wrong with them."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    rate_hz: float = 800.0  # Hz, packets per board
    boards: tuple[int, ...] | None = None  # board ids (default: every wired board)
    noise_counts: float = 1.0  # counts, ADC noise std
    drift_counts_per_s: float = 0.0  # counts/s, offset drift
    loss: float = 0.0  # probability a packet is lost
    reorder: float = 0.0  # probability a packet is swapped with the board's next one
    battery_start_mv: float = 4100.0  # mV at t = 0
    battery_end_mv: float = 4100.0  # mV at the end of ``duration_s`` (a dying battery)
    duration_s: float = 10.0  # s, run length (the battery discharge spans it)
    dead: tuple[tuple[int, int], ...] = ()  # (board, channel) reading dead_value
    dead_value: float = 0.0  # counts
    seed: int = 0
    extra: dict = field(default_factory=dict)  # free-form, recorded in the run summary


class BoardSimulator:
    """Emits the boards' packets for a :class:`ForceTrace`.

    Args:
        trace: forces (T, N_s) of the wiring's taxels.
        cfg: rates, imperfections, destination.
        wiring: board channels -> taxels (default: the shipped file).
        calibration: the "true" lines of the simulated pads (default: the nominal file).
    """

    def __init__(
        self,
        trace: ForceTrace,
        cfg: SimConfig | None = None,
        wiring: Wiring | None = None,
        calibration: Calibration | None = None,
    ) -> None:
        self.trace, self.cfg = trace, cfg or SimConfig()
        self.wiring = wiring or load_wiring()
        self.calibration = calibration or load_calibration()
        if trace.forces.shape[1] != self.wiring.n_taxels:
            raise ValueError(
                f"trace has {trace.forces.shape[1]} taxels, the wiring {self.wiring.n_taxels}"
            )
        self.boards = tuple(self.cfg.boards or self.wiring.boards)
        self.rng = np.random.default_rng(self.cfg.seed)
        zero = self.calibration.zero()
        self._taxel = {b: np.array(self.wiring.taxels_of(b)) for b in self.boards}
        self._zero = {
            b: np.where(t >= 0, zero[np.maximum(t, 0)], zero.mean()) for b, t in self._taxel.items()
        }
        self._dead = {b: [c for bb, c in self.cfg.dead if bb == b] for b in self.boards}
        self._held: dict[int, bytes] = {}
        self.sent = 0
        self.lost = 0
        self.reordered = 0

    def raw(self, board: int, t: float) -> np.ndarray:
        """(n_channels,) raw counts of ``board`` at ``t`` s (noise drawn)."""
        cfg, tax = self.cfg, self._taxel[board]
        f = self.trace.at(t)
        force = np.where(tax >= 0, f[np.maximum(tax, 0)], 0.0)
        cal = self.calibration
        gain = np.where(tax >= 0, cal.gain[np.maximum(tax, 0)], 1.0)
        r = self._zero[board] + force / gain + cfg.drift_counts_per_s * t
        if cfg.noise_counts:
            r = r + self.rng.normal(0.0, cfg.noise_counts, r.shape)
        r[self._dead[board]] = cfg.dead_value
        return r

    def battery_mv(self, t: float) -> int:
        c = self.cfg
        a = min(max(t / c.duration_s, 0.0), 1.0) if c.duration_s > 0 else 1.0
        return int(round(c.battery_start_mv + a * (c.battery_end_mv - c.battery_start_mv)))

    def datagrams(self, k: int, stamp_us: int | None = None) -> list[bytes]:
        """The datagrams to send at sample ``k`` (every board's, less the lost ones, with a
        held-back packet released after its successor), stamped ``stamp_us``."""
        t = k / self.cfg.rate_hz
        stamp = int(t * 1e6) if stamp_us is None else stamp_us
        out = []
        for b in self.boards:
            data = encode_array(b, k, stamp, self.battery_mv(t), self.raw(b, t))
            if self.rng.random() < self.cfg.loss:
                self.lost += 1
                continue
            if b not in self._held and self.rng.random() < self.cfg.reorder:
                self._held[b] = data
                continue
            out.append(data)
            if b in self._held:
                out.append(self._held.pop(b))
                self.reordered += 1
        self.sent += len(out)
        return out

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> dict:
        """Send in real time to ``cfg.host:cfg.port`` until ``stop`` is set or ``duration_s``
        (default ``cfg.duration_s``) passes; returns counters and the achieved rate."""
        duration_s = self.cfg.duration_s if duration_s is None else duration_s
        stop = stop or threading.Event()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dest = (self.cfg.host, self.cfg.port)
        rate = self.cfg.rate_hz
        t0 = time.monotonic()
        k = 0
        try:
            while not stop.is_set():
                now = time.monotonic() - t0
                if now >= duration_s:
                    break
                due = int(now * rate) + 1
                while k < due:  # catch up in a burst after a late wake-up
                    for data in self.datagrams(k, time.monotonic_ns() // 1000):
                        sock.sendto(data, dest)
                    k += 1
                time.sleep(max(0.0, k / rate - (time.monotonic() - t0)))
        finally:
            sock.close()
        wall = time.monotonic() - t0
        return {
            "samples_per_board": k,
            "sent": self.sent,
            "lost": self.lost,
            "reordered": self.reordered,
            "wall_s": wall,
            "packets_per_s": self.sent / wall if wall > 0 else 0.0,
        }


__all__ = [
    "BoardSimulator",
    "ForceTrace",
    "SimConfig",
    "dataset_trace",
    "synthetic_trace",
]

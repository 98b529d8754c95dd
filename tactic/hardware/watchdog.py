"""Per-board receive state and the watchdog over it.

Failure modes (:class:`FaultKind`), each reported with its board (and channel):

- ``disconnected``: no packet from a wired board for ``timeout_s`` (or never);
- ``missing_packets``: over the last ``loss_window_s``, more than ``max_loss`` of the
  sequence numbers never arrived (gaps in ``seq``; late packets are not losses);
- ``low_battery``: the last packet's battery voltage is below ``low_battery_mv``;
- ``inactive_channel``: a wired channel whose raw readings over ``inactive_window_s`` are
  stuck (standard deviation below ``inactive_std``, an open input or a broken ADC path) or
  pinned to a rail (every reading within ``rail_margin`` counts of 0 or full scale: a short
  or an open pad).

Examples:
    >>> from tactic.hardware.wiring import load_wiring
    >>> w = load_wiring(); dog = Watchdog(WatchdogConfig(), w)
    >>> [f.kind.value for f in dog.check({}, now=0.0)][:1]
    ['disconnected']
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from tactic.hardware.packets import ADC_MAX, seq_delta
from tactic.hardware.wiring import Wiring

RESTART_GAP = 8000  # a seq this far behind the newest (10 s at 800 Hz) is a board reboot


class FaultKind(str, enum.Enum):
    DISCONNECTED = "disconnected"
    MISSING_PACKETS = "missing_packets"
    LOW_BATTERY = "low_battery"
    INACTIVE_CHANNEL = "inactive_channel"


@dataclass(frozen=True)
class Fault:
    """One watchdog finding: ``kind`` on ``board`` (``channel`` -1 for the whole board),
    ``taxel`` the taxel wired there (-1 for a board), ``detail`` a sentence with numbers."""

    kind: FaultKind
    board: int
    channel: int = -1
    taxel: int = -1
    detail: str = ""

    def __str__(self) -> str:
        where = f"board {self.board}" + (
            f" channel {self.channel} (taxel {self.taxel})" if self.channel >= 0 else ""
        )
        return f"{self.kind.value} on {where}: {self.detail}"


@dataclass
class WatchdogConfig:
    timeout_s: float = 0.2  # s without a packet -> disconnected (160 packets at 800 Hz)
    loss_window_s: float = 1.0  # s, window of the loss rate
    max_loss: float = 0.05  # fraction of packets lost in the window -> missing_packets
    low_battery_mv: int = 3500  # mV: a 1-cell LiPo near empty (3.7 V nominal, 4.2 V full)
    inactive_window_s: float = 1.0  # s of raw readings the channel test looks at
    inactive_std: float = 0.25  # counts: live ADC noise is ~1 count; a stuck input reads 0
    rail_margin: int = 2  # counts from 0 or 4095 that count as pinned to a rail


@dataclass
class BoardState:
    """What the driver knows of one board (updated by the receive thread).

    Attributes:
        board: id; n: channels; history: raw readings kept (samples).
        raw: (history, n) ring of the latest raw readings, counts; ``filled`` of them valid,
            ``head`` the next slot.
        last_seq: highest sequence number seen; first_seq: the first one.
        received: packets used; late: packets that arrived after a higher ``seq``
            (reordered, dropped by the causal filter); duplicates.
        battery_mv, last_recv (host monotonic s), last_stamp_us (packet t_us).
        marks: (time, received, expected) snapshots for the windowed loss rate.
    """

    board: int
    n: int
    history: int
    raw: np.ndarray = field(init=False)
    filled: int = 0
    head: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    received: int = 0
    late: int = 0
    restarts: int = 0
    duplicates: int = 0
    battery_mv: int = 0
    last_recv: float | None = None
    last_stamp_us: int = 0
    marks: deque = field(default_factory=lambda: deque(maxlen=4096))

    def __post_init__(self) -> None:
        self.raw = np.zeros((self.history, self.n))

    @property
    def expected(self) -> int:
        """Packets the board sent since the first one seen (from the sequence numbers)."""
        if self.first_seq is None:
            return 0
        return seq_delta(self.last_seq, self.first_seq) + 1

    @property
    def lost(self) -> int:
        """Sequence numbers never received (late arrivals counted as received)."""
        return max(self.expected - self.received - self.late, 0)

    def accept(self, seq: int) -> bool:
        """Book sequence number ``seq``; True when it is newer than every packet before
        (the filter uses it), False for a late or duplicate one."""
        if self.last_seq is None:
            self.first_seq = self.last_seq = seq
            self.received = 1
            return True
        d = seq_delta(seq, self.last_seq)
        if d > 0:
            self.last_seq = seq
            self.received += 1
            return True
        if d < -RESTART_GAP:  # the board rebooted and counts from 0 again
            self.restarts += 1
            self.first_seq = self.last_seq = seq
            self.received, self.late = 1, 0
            self.marks.clear()
            return True
        if d == 0:
            self.duplicates += 1
        else:
            self.late += 1
        return False

    def push_raw(self, raw: np.ndarray) -> None:
        self.raw[self.head] = raw
        self.head = (self.head + 1) % self.history
        self.filled = min(self.filled + 1, self.history)

    def recent(self, samples: int) -> np.ndarray:
        """The last ``samples`` raw readings (<= filled), oldest first, (W, n)."""
        w = min(samples, self.filled)
        idx = (self.head - w + np.arange(w)) % self.history
        return self.raw[idx]

    def stats(self) -> dict:
        return {
            "received": self.received,
            "expected": self.expected,
            "lost": self.lost,
            "late": self.late,
            "restarts": self.restarts,
            "duplicates": self.duplicates,
            "battery_mv": self.battery_mv,
        }


class Watchdog:
    """Checks every wired board's :class:`BoardState` against :class:`WatchdogConfig`.

    Args:
        cfg: thresholds.
        wiring: which boards and channels exist (unwired channels are not checked).
        rate_hz: the boards' packet rate (sizes the channel test's window).
    """

    def __init__(self, cfg: WatchdogConfig, wiring: Wiring, rate_hz: float = 800.0) -> None:
        self.cfg, self.wiring = cfg, wiring
        self.inactive_samples = max(2, round(cfg.inactive_window_s * rate_hz))

    def check(self, boards: dict[int, BoardState], now: float) -> list[Fault]:
        """Every fault at host time ``now`` (monotonic s)."""
        cfg, out = self.cfg, []
        for b in self.wiring.boards:
            st = boards.get(b)
            if st is None or st.last_recv is None:
                out.append(Fault(FaultKind.DISCONNECTED, b, detail="no packet received yet"))
                continue
            age = now - st.last_recv
            if age > cfg.timeout_s:
                out.append(
                    Fault(
                        FaultKind.DISCONNECTED,
                        b,
                        detail=f"last packet {age:.3f} s ago (> {cfg.timeout_s} s)",
                    )
                )
            st.marks.append((now, st.received + st.late, st.expected))
            while len(st.marks) > 1 and now - st.marks[0][0] > cfg.loss_window_s:
                st.marks.popleft()
            t0, r0, e0 = st.marks[0]
            sent = st.expected - e0
            if sent > 0:
                loss = 1.0 - (st.received + st.late - r0) / sent
                if loss > cfg.max_loss:
                    out.append(
                        Fault(
                            FaultKind.MISSING_PACKETS,
                            b,
                            detail=f"{loss:.1%} of {sent} packets lost in the last "
                            f"{now - t0:.2f} s",
                        )
                    )
            if st.battery_mv < cfg.low_battery_mv:
                out.append(
                    Fault(
                        FaultKind.LOW_BATTERY,
                        b,
                        detail=f"{st.battery_mv} mV < {cfg.low_battery_mv} mV",
                    )
                )
            out.extend(self.channel_faults(st))
        return out

    def channel_faults(self, st: BoardState) -> list[Fault]:
        """``inactive_channel`` faults of one board (only once a full window was received)."""
        if st.filled < self.inactive_samples:
            return []
        w = st.recent(self.inactive_samples)
        std = w.std(axis=0)
        m = self.cfg.rail_margin
        railed = np.all((w <= m) | (w >= ADC_MAX - m), axis=0)
        out = []
        for c, t in enumerate(self.wiring.taxels_of(st.board)):
            if t < 0:
                continue
            if railed[c]:
                why = f"pinned at {w[-1, c]:.0f} counts for {self.cfg.inactive_window_s} s"
            elif std[c] < self.cfg.inactive_std:
                why = f"std {std[c]:.2f} counts < {self.cfg.inactive_std} (stuck input)"
            else:
                continue
            out.append(Fault(FaultKind.INACTIVE_CHANNEL, st.board, c, t, why))
        return out


__all__ = ["BoardState", "Fault", "FaultKind", "Watchdog", "WatchdogConfig"]

"""The skin driver: UDP packets from the boards -> tared, calibrated, filtered forces at 100 Hz.

Per packet (receive thread, at each board's ~800 Hz): decode (:mod:`~tactic.hardware.packets`),
book the sequence number (a late or duplicate packet is counted and not filtered: the filter
is causal), keep the raw reading for the tare and the channel test, convert to Newtons with
the pad's calibration and the channel's zero (``force = gain * (raw - zero)``, ``zero`` the
accepted tare offset, else the calibration's own zero ``-bias / gain``), then median +
low-pass (:mod:`~tactic.hardware.filters`).

Per output tick (publish thread, ``publish_hz``): the taxel vector (N_s,) in the layout's order
(:mod:`~tactic.hardware.wiring`), clipped at 0 N (a force-sensing resistor cannot read a
pull), and a :class:`SkinStatus` from the :mod:`~tactic.hardware.watchdog`; subscribers are
called with the :class:`SkinFrame`. Forces of a disconnected board or an inactive channel
are held at their last value and flagged invalid (``status.valid``).

Examples:
    >>> drv = SkinDriver(DriverConfig(host="127.0.0.1", port=0))
    >>> drv.wiring.n_taxels, drv.calibration.n
    (22, 22)
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tactic.hardware.calibration import Calibration, load_calibration
from tactic.hardware.filters import FilterConfig, MedianLowPass
from tactic.hardware.packets import PacketError, decode_array
from tactic.hardware.tare import TareConfig, TareResult, tare_window
from tactic.hardware.watchdog import BoardState, Fault, FaultKind, Watchdog, WatchdogConfig
from tactic.hardware.wiring import Wiring, load_wiring

log = logging.getLogger(__name__)

DEFAULT_PORT = 9870


@dataclass
class DriverConfig:
    """Where to listen, how often to publish, and the processing stages' parameters."""

    host: str = "0.0.0.0"  # the boards send to this machine; tests use 127.0.0.1
    port: int = DEFAULT_PORT  # UDP port all boards send to (0: any free port)
    publish_hz: float = 100.0  # Hz, output stream (the paper's 100 Hz)
    filter: FilterConfig = field(default_factory=FilterConfig)
    tare: TareConfig = field(default_factory=TareConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    # packet t_us is the host's monotonic clock (the board simulator): latencies are recorded
    host_clock_stamps: bool = False
    rcvbuf_bytes: int = 1 << 21  # socket receive buffer: ~0.25 s of 4 boards at 800 Hz


@dataclass
class SkinStatus:
    """Health of one output frame.

    Attributes:
        ok: no fault.
        faults: every watchdog finding.
        valid: (N_s,) bool, taxels whose board is connected and whose channel is active.
        tared: (N_s,) bool, taxels zeroed by an accepted tare.
        stamps_us: board -> t_us of the newest packet in this frame.
    """

    ok: bool
    faults: tuple[Fault, ...]
    valid: np.ndarray
    tared: np.ndarray
    stamps_us: dict[int, int]


@dataclass
class SkinFrame:
    """One output sample: ``t`` host monotonic s, ``forces`` (N_s,) float32 N, ``status``."""

    t: float
    forces: np.ndarray
    status: SkinStatus


class SkinDriver:
    """Receives any number of boards on one UDP port and publishes the taxel forces.

    Args:
        cfg: addresses, rates, filter/tare/watchdog parameters.
        wiring: board channels -> taxels (default: the shipped ``kinova-22`` file).
        calibration: per-pad lines (default: the shipped nominal file, with a warning).

    Use as a context manager (``with SkinDriver(...) as drv:``) or ``start()`` / ``stop()``;
    :meth:`feed` and :meth:`publish` run one stage by hand (tests, replays).
    """

    def __init__(
        self,
        cfg: DriverConfig | None = None,
        wiring: Wiring | None = None,
        calibration: Calibration | None = None,
    ) -> None:
        self.cfg = cfg = cfg or DriverConfig()
        self.wiring = wiring or load_wiring()
        self.calibration = calibration or load_calibration()
        if self.calibration.n != self.wiring.n_taxels:
            raise ValueError(
                f"calibration {self.calibration.path} has {self.calibration.n} pads, the wiring "
                f"{self.wiring.path} {self.wiring.n_taxels} taxels"
            )
        n_ch = self.wiring.n_channels
        history = max(
            round(cfg.tare.window_s * cfg.filter.rate_hz),
            round(cfg.watchdog.inactive_window_s * cfg.filter.rate_hz),
            2,
        )
        self.boards = {b: BoardState(b, n_ch, history) for b in self.wiring.boards}
        self.watchdog = Watchdog(cfg.watchdog, self.wiring, cfg.filter.rate_hz)
        zero = self.calibration.zero()
        gain = self.calibration.gain
        self._taxel = {b: np.array(t) for b, t in self.wiring.channels.items()}  # (n_ch,) each
        self._wired = {b: t >= 0 for b, t in self._taxel.items()}
        self._gain = {
            b: np.where(w, gain[np.maximum(t, 0)], 0.0)
            for (b, t), w in zip(self._taxel.items(), self._wired.values(), strict=True)
        }
        self._zero = {
            b: np.where(self._wired[b], zero[np.maximum(t, 0)], 0.0) for b, t in self._taxel.items()
        }
        self._tared = np.zeros(self.wiring.n_taxels, bool)
        self._filters = {b: MedianLowPass(n_ch, cfg.filter) for b in self.wiring.boards}
        self._force = {b: np.zeros(n_ch) for b in self.wiring.boards}
        self._held = np.zeros(self.wiring.n_taxels)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sock: socket.socket | None = None
        self._subscribers: list[Callable[[SkinFrame], None]] = []
        self._latest: SkinFrame | None = None
        self._new_frame = threading.Condition()
        self.unknown_boards: dict[int, int] = {}  # board id not in the wiring -> packets
        self.bad_packets = 0
        self.frames = 0
        self.recv_latency_us: list[int] = []  # per packet, with host-clock stamps only
        if not self.calibration.measured:
            log.warning(
                "skin forces use the NOMINAL calibration %s; run `tactic skin "
                "calibrate` and pass its file",
                self.calibration.path,
            )

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> SkinDriver:
        """Bind the socket and start the receive and publish threads."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.cfg.rcvbuf_bytes)
        s.bind((self.cfg.host, self.cfg.port))
        s.settimeout(0.05)
        self._sock = s
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self._receive_loop, name="skin-receive", daemon=True),
            threading.Thread(target=self._publish_loop, name="skin-publish", daemon=True),
        ]
        for t in self._threads:
            t.start()
        log.info(
            "skin driver listening on %s:%d for boards %s",
            self.cfg.host,
            self.port,
            list(self.wiring.boards),
        )
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SkinDriver:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The bound UDP port (useful with ``port=0``)."""
        return self._sock.getsockname()[1] if self._sock is not None else self.cfg.port

    # ------------------------------------------------------------------ per packet
    def feed(self, data: bytes, t_recv: float | None = None) -> bool:
        """Process one datagram received at host time ``t_recv`` (monotonic s); returns
        whether it reached the filter (False: malformed, unknown board, late, duplicate)."""
        t_recv = time.monotonic() if t_recv is None else t_recv
        try:
            board, seq, t_us, mv, _flags, raw = decode_array(data)
        except PacketError as e:
            self.bad_packets += 1
            if self.bad_packets <= 5:
                log.warning("dropped a malformed packet: %s", e)
            return False
        st = self.boards.get(board)
        if st is None or raw.size != st.n:
            self.unknown_boards[board] = self.unknown_boards.get(board, 0) + 1
            if self.unknown_boards[board] == 1:
                log.warning(
                    "packets from board %d (%d channels) not in the wiring %s",
                    board,
                    raw.size,
                    self.wiring.path,
                )
            return False
        if self.cfg.host_clock_stamps:
            self.recv_latency_us.append(int(t_recv * 1e6) - t_us)
        with self._lock:
            st.last_recv, st.battery_mv = t_recv, mv
            if not st.accept(seq):
                return False
            st.last_stamp_us = t_us
            x = raw.astype(np.float64)
            st.push_raw(x)
            self._force[board] = self._filters[board]((x - self._zero[board]) * self._gain[board])
        return True

    def _receive_loop(self) -> None:
        sock, buf = self._sock, bytearray(2048)
        while not self._stop.is_set():
            try:
                n = sock.recv_into(buf)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                raise
            self.feed(bytes(buf[:n]))

    # ------------------------------------------------------------------ output
    def publish(self, now: float | None = None) -> SkinFrame:
        """Form the output frame at host time ``now``, store it as :meth:`latest` and hand
        it to the subscribers."""
        now = time.monotonic() if now is None else now
        faults = tuple(self.watchdog.check(self.boards, now))
        valid = np.ones(self.wiring.n_taxels, bool)
        for f in faults:
            if f.kind is FaultKind.DISCONNECTED:
                valid[[t for t in self.wiring.taxels_of(f.board) if t >= 0]] = False
            elif f.kind is FaultKind.INACTIVE_CHANNEL:
                valid[f.taxel] = False
        with self._lock:
            stamps = {b: st.last_stamp_us for b, st in self.boards.items() if st.received}
            for b, t in self._taxel.items():
                w = self._wired[b]
                self._held[t[w]] = np.where(valid[t[w]], self._force[b][w], self._held[t[w]])
            forces = np.clip(self._held, 0.0, None).astype(np.float32)
            tared = self._tared.copy()
        frame = SkinFrame(now, forces, SkinStatus(not faults, faults, valid, tared, stamps))
        with self._new_frame:
            self._latest = frame
            self.frames += 1
            self._new_frame.notify_all()
        for cb in list(self._subscribers):
            cb(frame)
        return frame

    def _publish_loop(self) -> None:
        period = 1.0 / self.cfg.publish_hz
        t_next = time.monotonic() + period
        while not self._stop.is_set():
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.publish()
            t_next += period
            if time.monotonic() - t_next > 10 * period:  # far behind (suspended): resync
                t_next = time.monotonic() + period

    def latest(self) -> SkinFrame | None:
        """The newest frame (None before the first)."""
        return self._latest

    def wait_frame(self, timeout: float = 1.0, after: int | None = None) -> SkinFrame:
        """Block until a frame newer than frame count ``after`` (default: the current) exists.

        Raises:
            TimeoutError: none within ``timeout`` s (is the driver started?).
        """
        after = self.frames if after is None else after
        with self._new_frame:
            if not self._new_frame.wait_for(lambda: self.frames > after, timeout):
                raise TimeoutError(f"no skin frame within {timeout} s")
            return self._latest

    def subscribe(self, callback: Callable[[SkinFrame], None]) -> None:
        """Call ``callback(frame)`` on the publish thread after every frame (keep it short)."""
        self._subscribers.append(callback)

    # ------------------------------------------------------------------ tare
    def tare(self, wait_s: float = 2.0) -> dict[int, TareResult]:
        """Tare every wired channel from its recent raw window (the acceptance rule of
        :mod:`~tactic.hardware.tare`); waits up to ``wait_s`` for full windows.

        Returns:
            board -> its :class:`TareResult`; rejected channels keep their zero and are
            logged with their variance.

        Raises:
            TimeoutError: a board sent fewer than 2 samples within ``wait_s``.
        """
        need = max(2, round(self.cfg.tare.window_s * self.cfg.filter.rate_hz))
        deadline = time.monotonic() + wait_s
        while any(st.filled < need for st in self.boards.values()):
            if time.monotonic() > deadline:
                break
            time.sleep(0.01)
        out = {}
        with self._lock:
            for b, st in self.boards.items():
                if st.filled < 2:
                    raise TimeoutError(f"board {b}: {st.filled} samples in {wait_s} s, cannot tare")
                res = tare_window(st.recent(need), self.cfg.tare)
                ok = res.accepted & self._wired[b]
                self._zero[b] = np.where(ok, res.offset, self._zero[b])
                self._filters[b].reset()
                self._tared[self._taxel[b][ok]] = True
                out[b] = res
                for c in np.flatnonzero(~res.accepted & self._wired[b]):
                    log.warning(
                        "tare rejected on board %d channel %d (taxel %d): variance %.1f "
                        ">= %.1f counts^2",
                        b,
                        c,
                        self._taxel[b][c],
                        res.variance[c],
                        self.cfg.tare.max_variance,
                    )
        return out

    # ------------------------------------------------------------------ statistics
    def stats(self) -> dict:
        """Counters per board, frames, malformed and unknown-board packets."""
        return {
            "boards": {b: st.stats() for b, st in self.boards.items()},
            "frames": self.frames,
            "bad_packets": self.bad_packets,
            "unknown_boards": dict(self.unknown_boards),
        }


__all__ = ["DEFAULT_PORT", "DriverConfig", "SkinDriver", "SkinFrame", "SkinStatus"]

"""The skin boards' UDP packet, version 1: a fixed little-endian header, then the raw channels.

One datagram per board sample (a Feather M0 WiFi board sends ~800 per second). Layout
(``struct`` format ``<2sBBBBHIQ`` then ``N`` x ``<H``, 20 + 2 N bytes):

======  =====  ===========  ===============================================================
offset  bytes  field        meaning
======  =====  ===========  ===============================================================
0       2      magic        ``b"TS"`` (tactile skin); anything else is not ours
2       1      version      :data:`VERSION` (1); a driver refuses other versions
3       1      board        board id, 0..255 (the wiring file maps it to a mount)
4       1      n_channels   N, raw channels that follow (6 on a Feather: A0..A5)
5       1      flags        bit 0: the board's ADC saturated in this sample; others 0
6       2      battery_mv   battery voltage, millivolts
8       4      seq          sample counter, +1 per packet, wraps at 2**32
12      8      t_us         board clock at the ADC read, microseconds
20      2 N    channels     raw 12-bit ADC counts (0..4095), uint16 each
======  =====  ===========  ===============================================================

The board clock is not the host's: the driver measures latency with its own receive clock.
The board simulator (:mod:`tactic.hardware.simulator`) stamps packets with the host's
``time.monotonic_ns() // 1000`` instead, so that loopback runs measure end-to-end latency.

Examples:
    >>> p = Packet(board=2, seq=7, t_us=1_000, battery_mv=3900, raw=(10, 20, 4095))
    >>> data = encode(p)
    >>> len(data), decode(data) == p
    (26, True)
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

MAGIC = b"TS"
VERSION = 1
HEADER = struct.Struct("<2sBBBBHIQ")
ADC_MAX = 4095  # 12-bit ADC of the SAMD21 (Feather M0)
FLAG_SATURATED = 1


class PacketError(ValueError):
    """A datagram that is not a valid skin packet (says why)."""


@dataclass(frozen=True)
class Packet:
    """One board sample.

    Attributes:
        board: board id.
        seq: sample counter (uint32, wraps).
        t_us: board clock, microseconds.
        battery_mv: battery voltage, mV.
        raw: N raw ADC counts.
        flags: bit field (:data:`FLAG_SATURATED`).
    """

    board: int
    seq: int
    t_us: int
    battery_mv: int
    raw: tuple[int, ...]
    flags: int = 0


def encode(p: Packet) -> bytes:
    """The datagram of ``p`` (20 + 2 N bytes)."""
    n = len(p.raw)
    return HEADER.pack(
        MAGIC, VERSION, p.board, n, p.flags, p.battery_mv, p.seq & 0xFFFFFFFF, p.t_us
    ) + struct.pack(f"<{n}H", *p.raw)


def encode_array(
    board: int, seq: int, t_us: int, battery_mv: int, raw: np.ndarray, flags: int = 0
) -> bytes:
    """As :func:`encode`, from a (N,) array of counts (clipped to 0..ADC_MAX); the fast path
    of the simulator."""
    counts = np.clip(np.rint(raw), 0, ADC_MAX).astype("<u2")
    head = HEADER.pack(
        MAGIC, VERSION, board, counts.size, flags, battery_mv, seq & 0xFFFFFFFF, t_us
    )
    return head + counts.tobytes()


def decode(data: bytes) -> Packet:
    """Parse one datagram.

    Raises:
        PacketError: too short, wrong magic, unknown version or a length that disagrees
            with ``n_channels``.
    """
    if len(data) < HEADER.size:
        raise PacketError(f"{len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, board, n, flags, mv, seq, t_us = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise PacketError(f"packet version {version}, this driver reads version {VERSION}")
    if len(data) != HEADER.size + 2 * n:
        raise PacketError(f"{len(data)} bytes for {n} channels, expected {HEADER.size + 2 * n}")
    raw = struct.unpack_from(f"<{n}H", data, HEADER.size)
    return Packet(board=board, seq=seq, t_us=t_us, battery_mv=mv, raw=raw, flags=flags)


def decode_array(data: bytes) -> tuple[int, int, int, int, int, np.ndarray]:
    """The driver's fast path: ``(board, seq, t_us, battery_mv, flags, raw)`` with ``raw`` a
    (N,) uint16 array viewing ``data``; checks as :func:`decode`."""
    if len(data) < HEADER.size:
        raise PacketError(f"{len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, board, n, flags, mv, seq, t_us = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION or len(data) != HEADER.size + 2 * n:
        decode(data)  # raises with the reason
    return board, seq, t_us, mv, flags, np.frombuffer(data, "<u2", n, HEADER.size)


def seq_delta(new: int, old: int) -> int:
    """Signed difference ``new - old`` of two uint32 sequence numbers (wrap-aware).

    Examples:
        >>> seq_delta(2, 0xFFFFFFFF), seq_delta(5, 7)
        (3, -2)
    """
    d = (new - old) & 0xFFFFFFFF
    return d - (1 << 32) if d >= 1 << 31 else d


__all__ = [
    "ADC_MAX",
    "FLAG_SATURATED",
    "HEADER",
    "MAGIC",
    "VERSION",
    "Packet",
    "PacketError",
    "decode",
    "decode_array",
    "encode",
    "encode_array",
    "seq_delta",
]

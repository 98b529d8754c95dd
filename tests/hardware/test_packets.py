"""The UDP packet: round trips, refusals, wrap-around sequence numbers."""

import struct

import numpy as np
import pytest

from tactic.hardware.packets import (
    HEADER,
    MAGIC,
    VERSION,
    Packet,
    PacketError,
    decode,
    decode_array,
    encode,
    encode_array,
    seq_delta,
)


@pytest.mark.parametrize("n", [0, 1, 6, 32])
def test_round_trip(n):
    rng = np.random.default_rng(n)
    p = Packet(
        board=3,
        seq=2**32 - 1,
        t_us=2**40 + 5,
        battery_mv=3712,
        raw=tuple(int(x) for x in rng.integers(0, 4096, n)),
        flags=1,
    )
    data = encode(p)
    assert len(data) == 20 + 2 * n
    assert decode(data) == p
    board, seq, t_us, mv, flags, raw = decode_array(data)
    assert (board, seq, t_us, mv, flags, tuple(raw.tolist())) == (3, p.seq, p.t_us, 3712, 1, p.raw)


def test_layout_is_the_documented_one():
    data = encode(Packet(board=1, seq=0x01020304, t_us=7, battery_mv=4000, raw=(5, 4095)))
    assert data[:2] == MAGIC and data[2] == VERSION and data[3] == 1 and data[4] == 2
    assert struct.unpack_from("<I", data, 8)[0] == 0x01020304
    assert struct.unpack_from("<2H", data, 20) == (5, 4095)
    assert HEADER.size == 20


def test_encode_array_clips_and_rounds():
    raw = decode(encode_array(0, 1, 2, 3, np.array([-5.0, 10.4, 5000.0]))).raw
    assert raw == (0, 10, 4095)


@pytest.mark.parametrize(
    "data, why",
    [
        (b"TS\x01", "shorter"),
        (b"XX" + encode(Packet(0, 0, 0, 0, (1,)))[2:], "magic"),
        (
            encode(Packet(0, 0, 0, 0, (1,)))[:2] + b"\x02" + encode(Packet(0, 0, 0, 0, (1,)))[3:],
            "version",
        ),
        (encode(Packet(0, 0, 0, 0, (1, 2)))[:-2], "channels"),
    ],
)
def test_refused(data, why):
    with pytest.raises(PacketError, match=why):
        decode(data)
    with pytest.raises(PacketError, match=why):
        decode_array(data)


def test_seq_delta_wraps():
    assert seq_delta(0, 2**32 - 1) == 1
    assert seq_delta(2**32 - 1, 0) == -1
    assert seq_delta(10, 3) == 7

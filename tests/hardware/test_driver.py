"""The skin driver fed by the board simulator without sockets (simulated clock): every
watchdog failure mode, loss and reordering, tare, forces, calibration."""

import json

import numpy as np
import pytest

from tactic.hardware.calibration import (
    Calibration,
    fit_calibration,
    load_calibration,
    synthetic_recording,
)
from tactic.hardware.driver import DriverConfig, SkinDriver
from tactic.hardware.packets import Packet, encode
from tactic.hardware.simulator import BoardSimulator, ForceTrace, SimConfig, synthetic_trace
from tactic.hardware.watchdog import FaultKind
from tactic.hardware.wiring import load_wiring

# a quarter of the boards' rate keeps these tests fast; every window is in seconds, so the
# driver's behaviour is the same (the 800 Hz path is measured by `tactic skin bench`)
RATE = 200.0


def _sim(trace, **kw):
    return BoardSimulator(trace, SimConfig(rate_hz=RATE, **kw))


def _driver(**filter_kw):
    cfg = DriverConfig(host="127.0.0.1", port=0)
    cfg.filter.rate_hz = RATE
    for k, v in filter_kw.items():
        setattr(cfg.filter, k, v)
    return SkinDriver(cfg)


def _feed(drv, sim, seconds, start=0, skip_boards=(), stop_after=None):
    """Feed ``seconds`` of the simulator's packets at simulated receive times, publishing at
    100 Hz; returns the last frame. ``stop_after``: board -> s after which it goes silent."""
    frame = None
    n = round(seconds * RATE)
    for k in range(start, start + n):
        t = k / RATE
        for data in sim.datagrams(k):
            board = data[3]
            if board in skip_boards or (stop_after and t > stop_after.get(board, np.inf)):
                continue
            drv.feed(data, t_recv=t)
        if k % round(RATE / 100) == 0:
            frame = drv.publish(now=t)
    return frame


def _kinds(frame):
    return {(f.kind, f.board, f.channel) for f in frame.status.faults}


def test_healthy_boards_have_no_fault_and_forces_follow_the_trace():
    f = np.zeros((100, 22))
    f[:, 9] = 12.0  # a constant press on taxel 9 (forearm, board 1 channel 3)
    sim = _sim(ForceTrace(f, 100.0), noise_counts=1.0)
    drv = _driver()
    frame = _feed(drv, sim, 1.2)
    assert frame.status.ok and frame.status.valid.all()
    want = np.zeros(22)
    want[9] = 12.0
    # 1 count of noise (0.029 N) through median + 20 Hz low-pass, plus rounding to counts
    np.testing.assert_allclose(frame.forces, want, atol=0.1)
    assert frame.forces.dtype == np.float32 and frame.forces.shape == (22,)


def test_disconnected_board_never_seen_and_gone_silent():
    sim = _sim(synthetic_trace(2.0))
    drv = _driver()
    frame = _feed(drv, sim, 1.2, skip_boards=(2,), stop_after={3: 0.5})
    kinds = _kinds(frame)
    assert (FaultKind.DISCONNECTED, 2, -1) in kinds
    assert (FaultKind.DISCONNECTED, 3, -1) in kinds
    assert not any(b in (0, 1) for _, b, _ in kinds)
    w = load_wiring()
    assert not frame.status.valid[[t for t in w.taxels_of(3) if t >= 0]].any()
    assert frame.status.valid[:12].all()
    detail = next(f.detail for f in frame.status.faults if f.board == 3)
    assert "s ago" in detail


def test_missing_packets_reported_per_board_with_the_loss_rate():
    sim = _sim(synthetic_trace(2.0), loss=0.2, seed=1)
    drv = _driver()
    frame = _feed(drv, sim, 1.5)
    lossy = {b for k, b, _ in _kinds(frame) if k is FaultKind.MISSING_PACKETS}
    assert lossy == {0, 1, 2, 3}
    # below the threshold: no report
    sim2 = _sim(synthetic_trace(2.0), loss=0.01, seed=1)
    drv2 = _driver()
    assert not any(k is FaultKind.MISSING_PACKETS for k, _, _ in _kinds(_feed(drv2, sim2, 1.5)))


def test_low_battery_appears_when_the_battery_dies():
    sim = _sim(synthetic_trace(2.0), battery_start_mv=3900, battery_end_mv=3300, duration_s=2.0)
    drv = _driver()
    early = _feed(drv, sim, 0.5)
    assert not any(k is FaultKind.LOW_BATTERY for k, _, _ in _kinds(early))
    late = _feed(drv, sim, 1.5, start=round(0.5 * RATE))  # battery at 3300-3450 mV by now
    assert {b for k, b, _ in _kinds(late) if k is FaultKind.LOW_BATTERY} == {0, 1, 2, 3}
    assert "mV" in next(f.detail for f in late.status.faults if f.kind is FaultKind.LOW_BATTERY)


@pytest.mark.parametrize("value", [0.0, 4095.0, 1234.0])
def test_inactive_channel_reported_with_board_channel_and_taxel(value):
    sim = _sim(synthetic_trace(2.0), dead=((1, 3), (2, 0)), dead_value=value)
    drv = _driver()
    frame = _feed(drv, sim, 1.2)
    found = {
        (f.board, f.channel, f.taxel)
        for f in frame.status.faults
        if f.kind is FaultKind.INACTIVE_CHANNEL
    }
    assert found == {(1, 3, 9), (2, 0, 12)}
    assert not frame.status.valid[[9, 12]].any() and frame.status.valid.sum() == 20
    # the unconnected input of a wrist board (channel 5) is never reported


def test_packet_loss_and_reordering_are_counted_exactly():
    sim = _sim(synthetic_trace(2.0), loss=0.05, reorder=0.05, seed=3)
    drv = _driver()
    _feed(drv, sim, 1.0)
    st = drv.stats()["boards"]
    lost = sum(v["lost"] for v in st.values())
    late = sum(v["late"] for v in st.values())
    assert late == sim.reordered > 0
    # the simulator's last losses/held packets may lie past the newest sequence number seen
    assert sim.lost - 8 <= lost <= sim.lost and lost > 0
    assert (
        sum(v["received"] + v["late"] for v in st.values()) == sim.sent
    )  # every sent datagram arrived


def test_late_and_duplicate_packets_do_not_move_the_filter():
    drv = _driver(median_window=1)
    mk = lambda seq, v: encode(Packet(0, seq, 0, 4000, (v,) * 6))  # noqa: E731
    assert drv.feed(mk(10, 300), 0.0)
    before = drv._force[0].copy()
    assert not drv.feed(mk(9, 4000), 0.001)  # late
    assert not drv.feed(mk(10, 4000), 0.002)  # duplicate
    np.testing.assert_array_equal(drv._force[0], before)
    s = drv.boards[0].stats()
    assert (s["late"], s["duplicates"], s["received"]) == (1, 1, 1)


def test_board_reboot_restarts_the_counters():
    drv = _driver()
    mk = lambda seq: encode(Packet(0, seq, 0, 4000, (200,) * 6))  # noqa: E731
    for s in range(20000, 20010):
        drv.feed(mk(s), 0.0)
    drv.feed(mk(0), 0.01)
    st = drv.boards[0]
    assert st.restarts == 1 and st.lost == 0 and st.late == 0


def test_malformed_and_unknown_packets_are_counted_not_used():
    drv = _driver()
    assert not drv.feed(b"garbage", 0.0)
    assert not drv.feed(encode(Packet(9, 0, 0, 4000, (1,) * 6)), 0.0)
    assert not drv.feed(encode(Packet(0, 0, 0, 4000, (1,) * 3)), 0.0)  # wrong channel count
    s = drv.stats()
    assert s["bad_packets"] == 1 and s["unknown_boards"] == {9: 1, 0: 1}


def test_tare_zeroes_still_channels_and_rejects_a_loaded_one():
    f = np.zeros((100, 22))
    f[:, 3] = 5 + 4 * np.sin(np.linspace(0, 20, 100))  # a varying load on taxel 3
    sim = _sim(ForceTrace(f, 100.0), noise_counts=1.0, drift_counts_per_s=0.0, seed=2)
    drv = _driver()
    # boards whose real zero is 40 counts above the calibration's (an offset the tare removes)
    sim._zero = {b: z + 40 for b, z in sim._zero.items()}
    _feed(drv, sim, 0.7)
    res = drv.tare(wait_s=0.0)
    assert not res[0].accepted[3] and res[0].accepted[[0, 1, 2, 4, 5]].all()
    assert all(res[b].accepted[:5].all() for b in (1, 2, 3))
    frame = _feed(drv, sim, 0.5, start=round(0.7 * RATE))
    quiet = np.setdiff1d(np.arange(22), [3])
    assert np.abs(frame.forces[quiet]).max() < 0.15  # ~40 counts = 1.1 N without the tare
    assert frame.status.tared[quiet].all() and not frame.status.tared[3]


def test_calibration_fit_recovers_a_known_truth():
    rng = np.random.default_rng(0)
    truth = Calibration(rng.uniform(0.02, 0.04, 22), rng.uniform(-8, -4, 22))
    rec = synthetic_recording(truth, loads_n=60, noise=0.1, seed=1)
    cal, rep = fit_calibration(rec["pad"], rec["raw"], rec["force"], 22)
    np.testing.assert_allclose(cal.gain, truth.gain, rtol=0.01)
    np.testing.assert_allclose(cal.bias, truth.bias, atol=0.1)
    # residuals are the reference noise plus half a count of rounding
    assert 0.05 < rep["worst_rms"] < 0.2 and min(r["r2"] for r in rep["pads"]) > 0.99
    # the closed form of a line through exact points
    x = np.array([100.0, 300.0, 700.0])
    c1, r1 = fit_calibration(np.zeros(3, int), x, 0.05 * x - 3, 1)
    assert c1.gain[0] == pytest.approx(0.05) and c1.bias[0] == pytest.approx(-3.0)
    assert r1["worst_rms"] < 1e-9


def test_calibration_refuses_undetermined_or_negative_lines():
    with pytest.raises(ValueError, match="pad 1"):
        fit_calibration(np.array([0, 0, 1]), np.array([1.0, 2.0, 3.0]), np.arange(3.0), 2)
    with pytest.raises(ValueError, match="not positive"):
        fit_calibration(np.zeros(3, int), np.array([1.0, 2.0, 3.0]), -np.arange(3.0), 1)


def test_calibration_file_round_trip_and_the_driver_uses_it(tmp_path):
    cal = Calibration(np.full(22, 0.05), np.full(22, -10.0))
    path = tmp_path / "cal.json"
    cal.save(path, {"worst_rms": 0.1})
    back = load_calibration(path)
    np.testing.assert_array_equal(back.gain, cal.gain)
    assert json.loads(path.read_text())["fit"]["worst_rms"] == 0.1
    drv = SkinDriver(DriverConfig(port=0), calibration=back)
    drv.feed(encode(Packet(0, 0, 0, 4000, (400,) * 6)), 0.0)  # 0.05 * 400 - 10 = 10 N
    np.testing.assert_allclose(drv.publish(now=0.0).forces[:6], 10.0, rtol=1e-6)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"gain": [1.0, -1.0], "bias": [0.0, 0.0]}))
    with pytest.raises(ValueError, match="positive"):
        load_calibration(bad)


def test_wiring_matches_the_kinova22_layout_and_refuses_bad_files(tmp_path):
    from tactic.robots import load_layout

    w = load_wiring()
    w.check_layout(load_layout("kinova3", "kinova-22").groups)
    assert w.channel_of(17) == (3, 0)
    spec = json.loads(w.path and open(w.path).read())
    spec["boards"][1]["channels"][0] = 0  # taxel 0 wired twice, taxel 6 missing
    p = tmp_path / "w.json"
    p.write_text(json.dumps(spec))
    with pytest.raises(ValueError, match="each once"):
        load_wiring(p)

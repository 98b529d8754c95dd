"""``tactic skin``: the tactile skin's driver, board simulator, calibration and benchmark.

tactic skin simulate --duration 10                    4 boards x 800 Hz on 127.0.0.1:9870
tactic skin simulate --trace data/maze_v0 --episode 0 --loss 0.02 --dead 1:3
                                                      a stored episode's forces, with faults
tactic skin listen --duration 10 --tare               the driver (alias: drive); JSON at the end
tactic skin listen --calibration calib.json --ros2    ... published on ROS 2 (needs rclpy)
tactic skin calibrate --recording pairs.npz --out calib.json --plot calib.png
tactic skin calibrate --recording pairs.npz --make-synthetic --out calib.json
                                                      a dry run on a synthetic recording
tactic skin bench --boards 4 --rate 800 --duration 15 simulator -> driver -> observation:
                                                      packets/s, loss, latency, CPU (JSON)

A recording for ``calibrate`` is an ``.npz`` with three (M,) arrays: ``pad`` (int, the pad
loaded), ``raw`` (its reading, ADC counts) and ``force`` (the reference sensor, N).
"""

from __future__ import annotations

import json
import logging
import os
import resource
import subprocess
import sys
import threading
import time

import numpy as np

from tactic.cli.options import VerbParser

log = logging.getLogger(__name__)


def _dead(text: str) -> tuple[int, int]:
    try:
        b, c = text.split(":")
        return int(b), int(c)
    except ValueError:
        raise SystemExit(f"--dead takes BOARD:CHANNEL, got {text!r}") from None


def _parser() -> VerbParser:
    from tactic.hardware.driver import DEFAULT_PORT

    p = VerbParser(prog="tactic skin", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("simulate", help="emit the boards' packets from a force trace")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=DEFAULT_PORT)
    s.add_argument("--rate", type=float, default=800.0, help="Hz, packets per board")
    s.add_argument("--boards", type=int, nargs="+", default=None, help="board ids (all wired)")
    s.add_argument("--duration", type=float, default=10.0, help="s")
    s.add_argument("--trace", default="synthetic", help="'synthetic' or a dataset directory")
    s.add_argument("--episode", default="0", help="episode number or name in the dataset")
    s.add_argument("--noise", type=float, default=1.0, help="ADC noise std, counts")
    s.add_argument("--drift", type=float, default=0.0, help="offset drift, counts/s")
    s.add_argument("--loss", type=float, default=0.0, help="packet loss probability")
    s.add_argument("--reorder", type=float, default=0.0, help="reordering probability")
    s.add_argument("--battery-start", type=float, default=4100.0, help="mV")
    s.add_argument("--battery-end", type=float, default=4100.0, help="mV at the end")
    s.add_argument(
        "--dead",
        type=_dead,
        action="append",
        default=[],
        metavar="B:C",
        help="a dead channel (repeatable)",
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--wiring", default=None, help="wiring JSON (default: kinova-22)")
    s.add_argument("--calibration", default=None, help="the simulated pads' calibration")

    for name in ("listen", "drive"):
        d = sub.add_parser(
            name, help="run the skin driver" + (" (= listen)" if name == "drive" else "")
        )
        d.add_argument("--host", default="0.0.0.0")
        d.add_argument("--port", type=int, default=DEFAULT_PORT)
        d.add_argument("--duration", type=float, default=0.0, help="s (0: until Ctrl-C)")
        d.add_argument("--tare", action="store_true", help="tare once the windows are full")
        d.add_argument("--calibration", default=None, help="calibration JSON (default: nominal)")
        d.add_argument("--wiring", default=None, help="wiring JSON (default: kinova-22)")
        d.add_argument("--median-window", type=int, default=None, help="samples")
        d.add_argument("--cutoff-hz", type=float, default=None, help="low-pass corner, Hz")
        d.add_argument("--status-every", type=float, default=1.0, help="s between status logs")
        d.add_argument("--ros2", action="store_true", help="publish on ROS 2 (needs rclpy)")

    c = sub.add_parser("calibrate", help="fit the per-pad linear calibration")
    c.add_argument("--recording", required=True, help=".npz with pad, raw, force (M,) arrays")
    c.add_argument("--out", required=True, help="calibration JSON to write")
    c.add_argument("--plot", default=None, help="PNG of the fits and residuals")
    c.add_argument("--pads", type=int, default=22, help="N_s")
    c.add_argument(
        "--make-synthetic",
        action="store_true",
        help="first write a synthetic recording (known truth) to --recording",
    )
    c.add_argument("--seed", type=int, default=0)

    b = sub.add_parser("bench", help="simulator -> driver -> observation: rates, latency, CPU")
    b.add_argument("--boards", type=int, default=4)
    b.add_argument("--rate", type=float, default=800.0, help="Hz per board")
    b.add_argument("--duration", type=float, default=15.0, help="s")
    b.add_argument("--loss", type=float, default=0.0)
    b.add_argument("--reorder", type=float, default=0.0)
    b.add_argument("--control-hz", type=float, default=40.0, help="observation reads per s")
    return p


def _simulate(a) -> dict:
    from tactic.hardware.calibration import load_calibration
    from tactic.hardware.simulator import BoardSimulator, SimConfig, dataset_trace, synthetic_trace
    from tactic.hardware.wiring import load_wiring

    wiring = load_wiring(a.wiring)
    if a.trace == "synthetic":
        trace = synthetic_trace(max(a.duration, 1.0), wiring.n_taxels, seed=a.seed)
    else:
        ep = int(a.episode) if a.episode.isdigit() else a.episode
        trace = dataset_trace(a.trace, ep)
    cfg = SimConfig(
        host=a.host,
        port=a.port,
        rate_hz=a.rate,
        boards=tuple(a.boards) if a.boards else None,
        noise_counts=a.noise,
        drift_counts_per_s=a.drift,
        loss=a.loss,
        reorder=a.reorder,
        battery_start_mv=a.battery_start,
        battery_end_mv=a.battery_end,
        duration_s=a.duration,
        dead=tuple(a.dead),
        seed=a.seed,
    )
    sim = BoardSimulator(trace, cfg, wiring, load_calibration(a.calibration))
    log.info(
        "simulating boards %s at %.0f Hz -> %s:%d for %.1f s (trace %s)",
        sim.boards,
        a.rate,
        a.host,
        a.port,
        a.duration,
        trace.source,
    )
    out = sim.run()
    return {**out, "boards": list(sim.boards), "trace": trace.source}


def _make_driver(a, **overrides):
    from tactic.hardware.calibration import load_calibration
    from tactic.hardware.driver import DriverConfig, SkinDriver
    from tactic.hardware.wiring import load_wiring

    cfg = DriverConfig(host=a.host, port=a.port, **overrides)
    if getattr(a, "median_window", None) is not None:
        cfg.filter.median_window = a.median_window
    if getattr(a, "cutoff_hz", None) is not None:
        cfg.filter.cutoff_hz = a.cutoff_hz
    return SkinDriver(cfg, load_wiring(a.wiring), load_calibration(a.calibration))


def _listen(a) -> dict:
    drv = _make_driver(a)
    with drv:
        if a.ros2:
            from tactic.hardware.ros2 import SkinRos2Bridge

            bridge = SkinRos2Bridge(drv)
            threading.Thread(target=bridge.spin, daemon=True).start()
        t0 = time.monotonic()
        tared = False
        try:
            while a.duration <= 0 or time.monotonic() - t0 < a.duration:
                time.sleep(
                    min(a.status_every, max(a.duration - (time.monotonic() - t0), 0.01))
                    if a.duration > 0
                    else a.status_every
                )
                if a.tare and not tared:
                    res = drv.tare()
                    n_ok = sum(int(r.accepted.sum()) for r in res.values())
                    log.info("tare: %d channels accepted", n_ok)
                    tared = True
                f = drv.latest()
                if f is not None:
                    log.info(
                        "max force %.2f N on taxel %d; %s",
                        float(f.forces.max()),
                        int(f.forces.argmax()),
                        "ok" if f.status.ok else "; ".join(str(x) for x in f.status.faults),
                    )
        except KeyboardInterrupt:
            pass
        f = drv.latest()
        return {
            **drv.stats(),
            "faults": [str(x) for x in f.status.faults] if f else [],
            "forces": f.forces.tolist() if f else None,
        }


def _calibrate(a) -> dict:
    from tactic.hardware.calibration import (
        Calibration,
        fit_calibration,
        load_calibration,
        plot_calibration,
        synthetic_recording,
    )

    if a.make_synthetic:
        rng = np.random.default_rng(a.seed)
        nominal = load_calibration()
        truth = Calibration(
            nominal.gain[: a.pads] * rng.uniform(0.8, 1.2, a.pads),
            nominal.bias[: a.pads] + rng.normal(0, 0.5, a.pads),
        )
        np.savez(a.recording, **synthetic_recording(truth, seed=a.seed))
        log.info("wrote a synthetic recording to %s", a.recording)
    rec = np.load(a.recording)
    missing = {"pad", "raw", "force"} - set(rec.files)
    if missing:
        raise SystemExit(f"{a.recording}: missing arrays {sorted(missing)} (need pad, raw, force)")
    cal, report = fit_calibration(rec["pad"], rec["raw"], rec["force"], a.pads)
    cal.save(a.out, report)
    if a.plot:
        plot_calibration(rec["pad"], rec["raw"], rec["force"], cal, a.plot)
    log.info("wrote %s; worst pad RMS residual %.3f N", a.out, report["worst_rms"])
    return {
        "out": a.out,
        "worst_rms_N": report["worst_rms"],
        "rms_N": [r["rms"] for r in report["pads"]],
    }


def _pct(x) -> dict:
    x = np.asarray(x, dtype=np.float64)
    if not x.size:
        return {}
    return {k: float(np.percentile(x, q)) for k, q in (("p50", 50), ("p90", 90), ("p99", 99))}


def bench(
    boards: int = 4,
    rate: float = 800.0,
    duration: float = 15.0,
    loss: float = 0.0,
    reorder: float = 0.0,
    control_hz: float = 40.0,
) -> dict:
    """Simulator (a subprocess) -> driver (this process) -> a 40 Hz observation reader.

    Returns sustained packets/s, loss, latencies (ms: packet send -> driver receive, send ->
    published frame, send -> observation TensorDict), frame rate and the driver process'
    CPU use (% of one core, receive + publish + the reader threads).
    """
    from tactic.hardware.driver import DriverConfig, SkinDriver
    from tactic.hardware.transport import tactile_tensor

    drv = SkinDriver(DriverConfig(host="127.0.0.1", port=0, host_clock_stamps=True))
    frame_age, obs_age = [], []
    measuring = threading.Event()  # only frames while the simulator sends count

    def on_frame(f) -> None:
        if measuring.is_set():
            now_us = time.monotonic_ns() // 1000
            frame_age.extend((now_us, now_us - s) for s in f.status.stamps_us.values())

    drv.subscribe(on_frame)
    with drv:
        ids = [str(b) for b in drv.wiring.boards[:boards]]
        cmd = [
            sys.executable,
            "-m",
            "tactic",
            "skin",
            "simulate",
            "--port",
            str(drv.port),
            "--rate",
            str(rate),
            "--duration",
            str(duration),
            "--loss",
            str(loss),
            "--reorder",
            str(reorder),
            "--boards",
            *ids,
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # measure once the simulator is up (its interpreter start is not the driver's cost)
        t_wait = time.monotonic()
        while drv.boards[drv.wiring.boards[0]].received == 0:
            if time.monotonic() - t_wait > 60 or proc.poll() is not None:
                proc.kill()
                raise RuntimeError(f"the simulator sent nothing: {proc.stderr.read()[-2000:]}")
            time.sleep(0.01)
        ru0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        n0 = sum(st.received + st.late for st in drv.boards.values())
        lat0 = len(drv.recv_latency_us)
        frames0 = drv.frames
        measuring.set()
        period = 1.0 / control_hz
        t_next = time.monotonic()
        while proc.poll() is None:
            f = drv.latest()
            if f is not None:
                td_tactile = tactile_tensor(f)  # what a controller's observation holds
                now_us = time.monotonic_ns() // 1000
                obs_age.extend((now_us, now_us - s) for s in f.status.stamps_us.values())
                del td_tactile
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        measuring.clear()
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        n1 = sum(st.received + st.late for st in drv.boards.values())
        t1 = max(st.last_recv or 0.0 for st in drv.boards.values())
        frames1 = drv.frames
        sim_out = json.loads(proc.communicate(timeout=60)[0] or "{}")
        stats = drv.stats()
    wall = t1 - t0
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    per_board = [v for b, v in stats["boards"].items() if v["received"]]
    expected = sum(v["expected"] for v in per_board)
    lost = sum(v["lost"] for v in per_board)
    lat = np.asarray(drv.recv_latency_us[lat0:]) / 1e3

    def until_last_packet(ages):  # ms; frames after the simulator's last packet are stale
        return np.array([a for t, a in ages if t <= t1 * 1e6], dtype=np.float64) / 1e3

    return {
        "boards": boards,
        "rate_hz": rate,
        "duration_s": wall,
        "packets_per_s": (n1 - n0) / wall,
        "target_packets_per_s": boards * rate,
        "simulator_packets_per_s": sim_out.get("packets_per_s"),
        "loss_fraction": lost / expected if expected else 0.0,
        "late_packets": sum(v["late"] for v in per_board),
        "latency_ms": {
            "receive": _pct(lat),
            "frame": _pct(until_last_packet(frame_age)),
            "observation": _pct(until_last_packet(obs_age)),
        },
        "frames_per_s": (frames1 - frames0) / wall,
        "driver_cpu_percent": 100.0 * cpu / wall,
        "loadavg_1min": os.getloadavg()[0],  # the machine's load at the end (cores are shared)
    }


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    if a.cmd == "simulate":
        out = _simulate(a)
    elif a.cmd in ("listen", "drive"):
        out = _listen(a)
    elif a.cmd == "calibrate":
        out = _calibrate(a)
    else:
        out = bench(a.boards, a.rate, a.duration, a.loss, a.reorder, a.control_hz)
    print(json.dumps(out, indent=1, default=str))
    return 0

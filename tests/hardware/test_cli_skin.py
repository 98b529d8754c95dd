"""`tactic skin`: calibrate writes the driver's file and a plot; simulate and listen run
against each other on 127.0.0.1."""

import json
import threading

import numpy as np

from tactic.cli import main
from tactic.hardware.calibration import load_calibration


def test_calibrate_on_a_synthetic_recording(tmp_path, capsys):
    rec, out, png = tmp_path / "pairs.npz", tmp_path / "cal.json", tmp_path / "cal.png"
    assert (
        main(
            [
                "skin",
                "calibrate",
                "--recording",
                str(rec),
                "--make-synthetic",
                "--out",
                str(out),
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res["worst_rms_N"] < 0.3 and len(res["rms_N"]) == 22
    cal = load_calibration(out)
    assert cal.measured and cal.n == 22 and png.stat().st_size > 10_000
    pairs = np.load(rec)
    assert set(pairs.files) == {"pad", "raw", "force"}


def test_simulate_and_listen_over_loopback(capsys):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = {}

    def listen():
        out["rc"] = main(
            [
                "skin",
                "listen",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--duration",
                "2.0",
                "--status-every",
                "0.5",
            ]
        )

    th = threading.Thread(target=listen)
    th.start()
    assert (
        main(
            [
                "skin",
                "simulate",
                "--port",
                str(port),
                "--duration",
                "1.5",
                "--rate",
                "200",
                "--loss",
                "0.05",
                "--dead",
                "0:1",
            ]
        )
        == 0
    )
    th.join()
    text = capsys.readouterr().out
    sim, drv = _two_json(text)
    assert out["rc"] == 0 and sim["lost"] > 0
    got = sum(b["received"] for b in drv["boards"].values())
    assert got > 0.8 * sim["sent"]


def _two_json(text):
    dec, i, objs = json.JSONDecoder(), 0, []
    while len(objs) < 2:
        while text[i].isspace():
            i += 1
        obj, i = dec.raw_decode(text, i)
        objs.append(obj)
    return objs

"""The measured run (slow): simulator subprocess -> driver at 4 boards x 800 Hz."""

import pytest


@pytest.mark.slow
def test_bench_sustains_the_boards_rate():
    from tactic.cli.skin import bench

    r = bench(boards=4, rate=800.0, duration=5.0)
    assert r["packets_per_s"] > 0.9 * r["target_packets_per_s"]
    assert r["loss_fraction"] < 0.01
    assert 90 < r["frames_per_s"] < 110
    assert r["latency_ms"]["receive"]["p50"] < 5.0

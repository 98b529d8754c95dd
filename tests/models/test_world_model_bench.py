"""The world-model benchmarks run and report consistent figures (tiny sizes)."""

import pytest

from tactic.bench.world_model import (
    _PredictorOnly,
    bench_encoder,
    bench_rollout,
    bench_train_throughput,
    config_model_args,
    count_flops,
    matmul_rate,
)
from tactic.models.predictor import DraftPredictor
from tactic.testing.models import tiny_world_model


def test_flop_count_of_a_linear_layer():
    import torch

    lin = torch.nn.Linear(8, 4)
    assert count_flops(lambda: lin(torch.zeros(3, 8))) == 2 * 3 * 8 * 4


def test_bench_functions_report_figures(wm_data):
    m = tiny_world_model(wm_data).eval()
    rate = matmul_rate(n=64, repeats=2)
    assert rate["gflops"] > 0
    enc = bench_encoder(m, batch=(1, 2), repeats=2)
    assert enc["batch_2"]["gflops_per_obs"] == pytest.approx(enc["batch_1"]["gflops_per_obs"])
    full = bench_rollout(m, 4, repeats=2, rate=rate["gflops"])
    assert full["gflops"] > 0 and full["measured_over_flop_bound"] > 0
    draft = _PredictorOnly(m, DraftPredictor(m.latent_dim, 10, 3, 16))
    assert bench_rollout(draft, 4, repeats=2)["median_ms"] > 0
    thr = bench_train_throughput(m, batch=2, steps=1, image_size=16)
    assert thr["windows_per_s"] > 0


def test_cpu_config_is_readable():
    args = config_model_args("world_model_cpu.yaml")
    assert args["backbone"] == "vit" and args["pred_depth"] >= 1

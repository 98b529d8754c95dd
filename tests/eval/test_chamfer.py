"""The Chamfer distance against a brute-force reference, and the Granular episode metrics."""

import itertools
import math

import numpy as np
import pytest
import torch

from tactic.eval.metrics import chamfer_distance, chamfer_distance_np, granular_metrics


def brute_force(a, b, squared=False):
    """Chamfer distance of two lists of points, by plain Python loops."""

    def d(p, q):
        s = sum((x - y) ** 2 for x, y in zip(p, q, strict=True))
        return s if squared else math.sqrt(s)

    ab = sum(min(d(p, q) for q in b) for p in a) / len(a)
    ba = sum(min(d(q, p) for p in a) for q in b) / len(b)
    return 0.5 * (ab + ba)


@pytest.mark.parametrize("squared", [False, True])
def test_batched_matches_brute_force(squared):
    gen = torch.Generator().manual_seed(0)
    a = torch.rand(4, 9, 3, generator=gen, dtype=torch.float64)
    b = torch.rand(4, 6, 3, generator=gen, dtype=torch.float64)
    got = chamfer_distance(a, b, squared=squared)
    assert got.shape == (4,)
    want = [brute_force(a[i].tolist(), b[i].tolist(), squared) for i in range(4)]
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=1e-12, atol=0)
    # chunked over the rows of a: the same numbers
    torch.testing.assert_close(chamfer_distance(a, b, squared=squared, chunk=2), got)
    # the NumPy single-pair version too
    for i in range(4):
        assert chamfer_distance_np(a[i].numpy(), b[i].numpy(), squared) == pytest.approx(
            want[i], rel=1e-12
        )


def test_properties():
    gen = torch.Generator().manual_seed(1)
    a = torch.rand(2, 3, 7, 3, generator=gen)  # two leading dimensions
    b = torch.rand(2, 3, 5, 3, generator=gen)
    d = chamfer_distance(a, b)
    assert d.shape == (2, 3) and (d > 0).all()
    torch.testing.assert_close(chamfer_distance(b, a), d)  # symmetric
    perm = torch.randperm(7, generator=gen)
    torch.testing.assert_close(chamfer_distance(a[..., perm, :], b), d)  # order-free
    assert torch.equal(chamfer_distance(a, a), torch.zeros(2, 3))
    # a known case: one point at distance 1 from the only point of b
    x = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    y = torch.tensor([[[0.0, 0.0, 0.0]]])
    assert chamfer_distance(x, y).item() == pytest.approx(0.25)
    assert chamfer_distance(x, y, squared=True).item() == pytest.approx(0.25)
    x[0, 1, 0] = 2.0
    assert chamfer_distance(x, y).item() == pytest.approx(0.5)
    assert chamfer_distance(x, y, squared=True).item() == pytest.approx(1.0)


def test_gradient_is_finite_where_points_coincide():
    a = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]], requires_grad=True)
    b = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.05, 0.0]]])
    chamfer_distance(a, b).sum().backward()
    assert torch.isfinite(a.grad).all()
    # the gradient of the moved point matches finite differences
    eps = 1e-3
    ap, am = a.detach().clone(), a.detach().clone()
    ap[0, 1, 1] += eps
    am[0, 1, 1] -= eps
    fd = (chamfer_distance(ap, b) - chamfer_distance(am, b)).item() / (2 * eps)
    assert a.grad[0, 1, 1].item() == pytest.approx(fd, rel=1e-3)


def test_shape_errors():
    with pytest.raises(ValueError, match="share"):
        chamfer_distance(torch.zeros(2, 3, 3), torch.zeros(3, 3, 3))
    with pytest.raises(ValueError, match="share"):
        chamfer_distance(torch.zeros(2, 3, 3), torch.zeros(2, 3, 2))
    with pytest.raises(ValueError, match="at least one"):
        chamfer_distance(torch.zeros(2, 0, 3), torch.zeros(2, 3, 3))


def test_granular_metrics():
    m = granular_metrics(np.array([0.06, 0.04, 0.03]), threshold=0.03)
    assert m == {"chamfer_final": 0.03, "chamfer_initial": 0.06,
                 "chamfer_reduction": pytest.approx(0.5), "chamfer_success": True}  # fmt: skip
    assert not granular_metrics(np.array([0.06, 0.0301]), 0.03)["chamfer_success"]
    with pytest.raises(ValueError):
        granular_metrics(np.array([]), 0.03)


def test_brute_force_reference_is_itself_right():
    """The reference against hand-computed sets of points on a line."""
    a, b = [(0.0,), (2.0,)], [(0.0,), (1.0,), (5.0,)]
    # a->b: 0, 1 -> 0.5 ; b->a: 0, 1, 3 -> 4/3 ; mean 11/12
    assert brute_force(a, b) == pytest.approx(11 / 12)
    for p, q in itertools.product([a], [b]):
        assert brute_force(p, q) == pytest.approx(brute_force(q, p))

"""Properties of the TRR loss (paper eqs. rawloss..finaloss) and the ablation losses."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import ConfigError
from leader.loss import (
    K_SCALE,
    LOSSES,
    U_CLAMP,
    get_loss,
    matching_loss,
    mean_euclidean_loss,
    trr_loss,
    trr_weights,
)

sizes = st.lists(st.integers(1, 12), min_size=1, max_size=4)


def _batch(seed: int, counts: list[int], u_range: float = U_CLAMP):
    gen = torch.Generator().manual_seed(seed)
    n = sum(counts)
    batch = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
    pred = torch.randn(n, 3, generator=gen, dtype=torch.float64) * 5
    gt = torch.randn(n, 3, generator=gen, dtype=torch.float64) * 5
    u = (torch.rand(n, generator=gen, dtype=torch.float64) * 2 - 1) * u_range
    return pred, gt, u, batch


@given(seed=st.integers(0, 10_000), counts=sizes)
def test_weights_are_per_scan_softmax_inside_clamp(seed, counts):
    _, _, u, batch = _batch(seed, counts)
    w = trr_weights(u, batch)
    for b in range(len(counts)):
        m = batch == b
        expect = torch.softmax(torch.atan(u[m]) * K_SCALE, dim=0)
        torch.testing.assert_close(w[m], expect)


@given(seed=st.integers(0, 10_000), counts=sizes)
def test_weight_ratio_at_most_ten(seed, counts):
    _, _, u, batch = _batch(seed, counts)
    w = trr_weights(u, batch)
    for b in range(len(counts)):
        wb = w[batch == b]
        assert float(wb.max() / wb.min()) <= 10.0 + 1e-9


def test_weight_ratio_bound_is_approached():
    u = torch.tensor([-U_CLAMP, U_CLAMP], dtype=torch.float64)
    w = trr_weights(u, torch.zeros(2, dtype=torch.int64))
    ratio = float(w[1] / w[0])
    assert 9.0 < ratio <= 10.0
    assert ratio == pytest.approx(math.exp(2 * math.atan(U_CLAMP) * K_SCALE))


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("magnitude", [U_CLAMP * 1.01, U_CLAMP * 3, 1e3])
def test_gradient_outside_clamp_pushes_u_back(sign, magnitude):
    pred, gt, u, batch = _batch(3, [8])
    u = u.clone()
    u[0] = sign * magnitude
    u.requires_grad_(True)
    trr_loss(pred, gt, u, batch).sum().backward()
    g = float(u.grad[0])
    assert g != 0.0
    # Gradient descent moves u against the gradient: back towards the clamp range.
    assert -g * sign < 0


def test_more_reliability_on_better_points_lowers_loss():
    pred, gt, u, batch = _batch(5, [20], u_range=3.0)
    u.requires_grad_(True)
    loss = trr_loss(pred, gt, u, batch).sum()
    loss.backward()
    err = torch.linalg.vector_norm(pred - gt, dim=1)
    better = err < loss.detach()
    assert torch.all(u.grad[better] < 0) and torch.all(u.grad[~better] > 0)


@given(seed=st.integers(0, 10_000), counts=st.lists(st.integers(1, 10), min_size=2, max_size=4))
def test_scans_do_not_interact(seed, counts):
    pred, gt, u, batch = _batch(seed, counts)
    base = trr_loss(pred, gt, u, batch)
    for b in range(len(counts)):
        m = batch == b
        alone = trr_loss(pred[m], gt[m], u[m], torch.zeros(int(m.sum()), dtype=torch.int64))
        torch.testing.assert_close(base[b], alone[0])
    # Perturbing scan 0 leaves the other losses bit-identical and their gradients zero on it.
    u2 = u.clone()
    u2[batch == 0] += 1.0
    u2.requires_grad_(True)
    other = trr_loss(pred, gt, u2, batch)
    assert torch.equal(other[1:], base[1:])
    other[1:].sum().backward()
    assert torch.all(u2.grad[batch == 0] == 0)


def test_mean_and_matching_losses():
    pred, gt, u, batch = _batch(7, [4, 6])
    err = torch.linalg.vector_norm(pred - gt, dim=1)
    mean = mean_euclidean_loss(pred, gt, u, batch)
    torch.testing.assert_close(mean, torch.stack([err[:4].mean(), err[4:].mean()]))
    sigma = torch.tensor([0.0, 0.5, 2.0, 0.99], dtype=torch.float64)
    b0 = torch.zeros(4, dtype=torch.int64)
    w = torch.tensor([1.0, 0.5, 0.01, 0.01], dtype=torch.float64)
    expect = (w / w.sum() * err[:4]).sum()
    torch.testing.assert_close(matching_loss(pred[:4], gt[:4], sigma, b0)[0], expect)
    assert get_loss("matching").reliability(sigma)[0] > get_loss("matching").reliability(sigma)[2]


def test_bad_shapes_raise():
    pred, gt, u, batch = _batch(0, [3])
    with pytest.raises(ConfigError, match="expected"):
        trr_loss(pred, gt[:2], u, batch)
    with pytest.raises(ConfigError, match="int64"):
        trr_loss(pred, gt, u, batch.int())
    with pytest.raises(ConfigError, match="loss"):
        get_loss("nope")


def _equation_weights(u: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    """Eq. point_weight written out per point from the paper (no code shared with leader)."""
    out = torch.empty_like(u)
    for b in batch.unique().tolist():
        m = batch == b
        s = [math.atan(v) * math.log(10.0) / math.pi for v in u[m].tolist()]
        c = [math.atan(min(max(v, -10 * math.pi), 10 * math.pi)) * math.log(10.0) / math.pi
             for v in u[m].tolist()]
        denom = sum(math.exp(min(si, ci)) for si, ci in zip(s, c, strict=True))
        out[m] = torch.tensor([math.exp(max(si, ci)) / denom for si, ci in zip(s, c, strict=True)],
                              dtype=u.dtype)
    return out


@given(seed=st.integers(0, 10_000), counts=sizes, u_range=st.sampled_from([50.0, 1e3, 1e6]))
def test_weights_follow_the_equation_outside_the_clamp(seed, counts, u_range):
    """u up to 1e6 (mostly outside [-10 pi, 10 pi]): the weights still follow eq. point_weight,
    the max/min ratio stays <= 10 (|K_s atan u| < ln(10) / 2), and they sum to >= 1 per scan:
    the softmax property holds exactly only inside the clamp."""
    _, _, u, batch = _batch(seed, counts, u_range=u_range)
    w = trr_weights(u, batch)
    torch.testing.assert_close(w, _equation_weights(u, batch), rtol=1e-12, atol=0)
    for b in range(len(counts)):
        m = batch == b
        wb = w[m]
        assert float(wb.max() / wb.min()) <= 10.0 + 1e-9
        outside = bool((u[m].abs() > U_CLAMP).any())
        total = float(wb.sum())
        assert total > 1.0 + 1e-12 if outside else total == pytest.approx(1.0, abs=1e-12)


def test_softmax_breaks_outside_the_clamp_by_the_truncated_factor():
    """One point above the clamp: its numerator uses the untruncated score, the denominator the
    truncated one, so w = softmax(truncated)_i * exp(K_s (atan u - atan 10 pi))."""
    u = torch.tensor([0.5, -2.0, 40.0], dtype=torch.float64)
    w = trr_weights(u, torch.zeros(3, dtype=torch.int64))
    cut = torch.atan(u.clamp(-U_CLAMP, U_CLAMP)) * K_SCALE
    soft = torch.softmax(cut, dim=0)
    torch.testing.assert_close(w[:2], soft[:2])
    factor = math.exp(K_SCALE * (math.atan(40.0) - math.atan(U_CLAMP)))
    assert factor > 1.0 + 1e-4
    assert float(w[2]) == pytest.approx(float(soft[2]) * factor, rel=1e-12)


def test_constants_are_the_papers():
    # eq. scale: K_s = ln(10) / pi bounds the weight ratio at 10; eq. trunc: [-10 pi, 10 pi]
    assert math.isclose(K_SCALE, math.log(10.0) / math.pi, rel_tol=1e-15)
    assert math.isclose(U_CLAMP, 10.0 * math.pi, rel_tol=1e-15)


def test_empty_batch_gives_no_scans_and_registry_specs_are_frozen():
    empty = torch.zeros(0, 3, dtype=torch.float64)
    none = torch.zeros(0, dtype=torch.int64)
    for name in ("trr", "mean", "matching"):
        assert get_loss(name).fn(empty, empty, none.double(), none).shape == (0,)
    with pytest.raises(AttributeError):
        get_loss("trr").fn = mean_euclidean_loss


def test_mean_loss_of_single_point_and_empty_scans():
    """A one-point scan's mean is its error; an empty scan (num_scans larger) gives 0."""
    pred, gt, u, _ = _batch(11, [3])
    batch = torch.tensor([0, 0, 2], dtype=torch.int64)  # scan 1 empty, scan 2 one point
    err = torch.linalg.vector_norm(pred - gt, dim=1)
    got = mean_euclidean_loss(pred, gt, u, batch, num_scans=3)
    torch.testing.assert_close(got, torch.stack([err[:2].mean(), err.new_zeros(()), err[2]]))


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_a_loss_trains_the_reliability_it_says_it_trains(name):
    """The flag that sends a model to the solver with every point (`test_select_ratio` 1)
    must match the loss: a loss trains a reliability exactly when its gradient reaches u."""
    pred, gt, u, batch = _batch(3, [5, 7])
    u.requires_grad_(True)
    spec = get_loss(name)
    pred.requires_grad_(True)  # so that every loss has a graph, whether u is in it or not
    (grad_u,) = torch.autograd.grad(spec.fn(pred, gt, u, batch).sum(), u, allow_unused=True)
    reaches_u = grad_u is not None and bool(grad_u.abs().max() > 0)
    assert spec.trains_reliability == reaches_u
    assert spec.test_select_ratio == (0.5 if reaches_u else 1.0)

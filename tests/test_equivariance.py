"""Exact azimuth-shift equivariance of the encoder and the regressor (paper sec. 3.1)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.model import LeaderNet, make_config
from tests import scenes
from tests.devices import DEVICES


def _match_rows(coords_a: torch.Tensor, coords_b: torch.Tensor, shift: int, period: int):
    """Index into b of each row of a shifted by ``shift`` azimuth units (mod period)."""
    moved = coords_a.clone()
    moved[:, 1] = torch.remainder(moved[:, 1] + shift, period)
    lookup = {tuple(c): i for i, c in enumerate(coords_b.tolist())}
    return torch.tensor([lookup[tuple(c)] for c in moved.tolist()])


def _outputs(net, coords, feats, shift):
    c = coords.copy()
    c[:, 0] = (c[:, 0] + shift) % net.config.projection.azimuth_bins
    with torch.no_grad():
        return net(net.make_input([torch.from_numpy(c)], [torch.from_numpy(feats)]))


def _max_abs(diff: torch.Tensor) -> float:
    """NaN-safe maximum: NaN anywhere gives NaN (Python's max() would drop it), so every
    `< bound` comparison on it fails."""
    return float(diff.abs().max()) if diff.numel() else 0.0


def _worst(diffs) -> float:
    """NaN-propagating maximum of several differences (np.max, not Python's max)."""
    return float(np.max(np.asarray(diffs, dtype=np.float64)))


def _assert_finite(out) -> None:
    for name in ("xyz_m3", "u_m", "features_mc"):
        assert torch.isfinite(getattr(out, name)).all(), name


def _check_shift(net, coords, feats, shift):
    base, moved = _outputs(net, coords, feats, 0), _outputs(net, coords, feats, shift)
    _assert_finite(base)
    _assert_finite(moved)
    assert base.coords_m4.shape == moved.coords_m4.shape
    idx = _match_rows(base.coords_m4.cpu(), moved.coords_m4.cpu(), shift,
                      net.config.projection.azimuth_bins).to(base.xyz_m3.device)
    feat_diff = _max_abs(moved.features_mc[idx] - base.features_mc)
    xyz_diff = _max_abs(moved.xyz_m3[idx] - base.xyz_m3)
    u_diff = _max_abs(moved.u_m[idx] - base.u_m)
    return feat_diff, xyz_diff, u_diff


@pytest.fixture(scope="module", params=DEVICES)
def tiny_net(request):
    torch.manual_seed(0)
    return LeaderNet(make_config("tiny")).eval().to(request.param)


@pytest.fixture(scope="module")
def small_scan():
    return scenes.voxelize_cylindrical(scenes.scan(seed=1, columns=1200), max_radius=40.0)


@settings(max_examples=6)
@given(multiple=st.integers(1, 63))
def test_tiny_encoder_commutes_with_shifts_by_16(tiny_net, small_scan, multiple):
    coords, feats = small_scan
    # 1e-4: float32 rounding; the measured worst over the ci examples is ~1e-6
    assert _worst(_check_shift(tiny_net, coords, feats, 16 * multiple)) < 1e-4


def test_tiny_train_mode_is_equivariant_too(small_scan):
    torch.manual_seed(1)
    # Batch statistics are permutation invariant; in float32 their summation order differs, so
    # check in float64 where only rounding at the 1e-12 level remains.
    net = LeaderNet(make_config("tiny")).double().train()
    coords, feats = small_scan
    assert _worst(_check_shift(net, coords, feats.astype(np.float64), 16 * 7)) < 1e-9


@pytest.mark.parametrize("shift", [8, 5, 1000])
def test_output_sites_are_the_stride_grid_of_the_shifted_input(tiny_net, small_scan, shift):
    """Any shift, on the stride grid or not: the output sites are exactly the stride-16 cells
    that contain a shifted input voxel (cyclic in azimuth). By 8 bins this regrids the voxels,
    so the set differs from the base output turned by 8 (which is off the grid)."""
    coords, feats = small_scan
    moved = _outputs(tiny_net, coords, feats, shift)
    _assert_finite(moved)
    shifted = coords.copy()
    shifted[:, 0] = (shifted[:, 0] + shift) % 1024
    expected = {(0, *c) for c in (np.floor_divide(shifted, 16) * 16).tolist()}
    got = {tuple(c) for c in moved.coords_m4.cpu().tolist()}
    assert got == expected and len(got) == len(moved.coords_m4)


def test_non_cyclic_encoder_breaks_equivariance(small_scan):
    """Control: without cyclic operators, shifting across the seam changes the output."""
    from dataclasses import replace

    cfg = make_config("tiny")
    cfg = replace(cfg, encoder=replace(cfg.encoder, cyclic=False))
    torch.manual_seed(0)
    net = LeaderNet(cfg).eval()
    coords, feats = small_scan
    assert _worst(_check_shift(net, coords, feats, 16 * 32)) > 1e-3


def _full_net(cyclic: bool) -> LeaderNet:
    from dataclasses import replace

    cfg = make_config("full")
    torch.manual_seed(0)
    return LeaderNet(replace(cfg, encoder=replace(cfg.encoder, cyclic=cyclic))).eval()


@pytest.fixture(scope="module")
def full_scan():
    return scenes.voxelize_cylindrical(scenes.scan(seed=2, columns=800), max_radius=25.0)


@pytest.mark.slow
@pytest.mark.parametrize("multiple", [5, 33])
def test_full_encoder_commutes_with_shifts_by_16(full_scan, multiple):
    coords, feats = full_scan
    diffs = _check_shift(_full_net(cyclic=True), coords, feats, 16 * multiple)
    assert np.isfinite(diffs).all() and _worst(diffs) < 1e-4, diffs  # measured ~1e-6


@pytest.mark.slow
def test_full_non_cyclic_control_breaks_equivariance(full_scan):
    """Control for the test above: the same check on a non-cyclic full encoder must fail."""
    coords, feats = full_scan
    assert _worst(_check_shift(_full_net(cyclic=False), coords, feats, 16 * 33)) > 1e-3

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


def _check_shift(net, coords, feats, shift):
    base, moved = _outputs(net, coords, feats, 0), _outputs(net, coords, feats, shift)
    assert base.coords_m4.shape == moved.coords_m4.shape
    idx = _match_rows(base.coords_m4.cpu(), moved.coords_m4.cpu(), shift,
                      net.config.projection.azimuth_bins).to(base.xyz_m3.device)
    feat_diff = (moved.features_mc[idx] - base.features_mc).abs().max().item()
    xyz_diff = (moved.xyz_m3[idx] - base.xyz_m3).abs().max().item()
    u_diff = (moved.u_m[idx] - base.u_m).abs().max().item()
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
    feat_diff, xyz_diff, u_diff = _check_shift(tiny_net, coords, feats, 16 * multiple)
    assert feat_diff < 1e-4 and xyz_diff < 1e-4 and u_diff < 1e-4


def test_tiny_train_mode_is_equivariant_too(small_scan):
    torch.manual_seed(1)
    # Batch statistics are permutation invariant; in float32 their summation order differs, so
    # check in float64 where only rounding at the 1e-12 level remains.
    net = LeaderNet(make_config("tiny")).double().train()
    coords, feats = small_scan
    assert max(_check_shift(net, coords, feats.astype(np.float64), 16 * 7)) < 1e-9


def test_shift_not_multiple_of_stride_changes_voxels(tiny_net, small_scan):
    """A shift by 8 bins is not a symmetry of the stride-16 grid: outputs are re-gridded."""
    coords, feats = small_scan
    base, moved = _outputs(tiny_net, coords, feats, 0), _outputs(tiny_net, coords, feats, 8)
    base.coords_m4, moved.coords_m4 = base.coords_m4.cpu(), moved.coords_m4.cpu()
    shifted = base.coords_m4.clone()
    shifted[:, 1] = (shifted[:, 1] + 8) % 1024
    assert not torch.equal(torch.sort(shifted[:, 1]).values, torch.sort(moved.coords_m4[:, 1])
                           .values)


def test_non_cyclic_encoder_breaks_equivariance(small_scan):
    """Control: without cyclic operators, shifting across the seam changes the output."""
    from dataclasses import replace

    cfg = make_config("tiny")
    cfg = replace(cfg, encoder=replace(cfg.encoder, cyclic=False))
    torch.manual_seed(0)
    net = LeaderNet(cfg).eval()
    coords, feats = small_scan
    assert max(_check_shift(net, coords, feats, 16 * 32)) > 1e-3


@pytest.mark.slow
def test_full_encoder_commutes_with_shifts_by_16():
    torch.manual_seed(0)
    net = LeaderNet(make_config("full")).eval()
    coords, feats = scenes.voxelize_cylindrical(scenes.scan(seed=2, columns=800),
                                                max_radius=25.0)
    for multiple in (5, 33):
        diffs = _check_shift(net, coords, feats, 16 * multiple)
        assert max(diffs) < 1e-4, diffs
    assert np.isfinite(diffs).all()

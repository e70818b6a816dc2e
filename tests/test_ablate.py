"""Ablation machinery: the Cartesian "w/o ST" grid, its non-cyclic encoder, per-quartile poses,
the study registry and its tables."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from leader.config import ProjectionConfig
from leader.errors import ConfigError
from leader.geometry.grids import cartesian_offset_m, voxel_points
from leader.geometry.se3 import make_pose, pose_error, rot_z
from leader.model import LeaderNet, make_config
from leader.pose import reliability_groups
from leader.preprocess import PreprocessConfig, preprocess_scan
from leader.relocalizer import Relocalizer
from tests import scenes
from tests.fitting import overfit_tiny

CARTESIAN = ProjectionConfig(grid="cartesian", max_range=50.0)
CART_PRE = PreprocessConfig(projection=CARTESIAN, phase_align=False)
T_GT = make_pose(rot_z(0.4), [12.0, -7.0, 1.0])


def _scan(seed: int = 3, columns: int = 1000) -> np.ndarray:
    return scenes.scan(seed=seed, columns=columns, azimuth_offset=0.37 * 2 * math.pi / columns,
                       max_range=50.0)


def test_cartesian_grid_voxelizes_xyz_with_the_same_voxel_size():
    scan = preprocess_scan(_scan(), CART_PRE)
    assert scan.coords_m3.min() >= 0
    centres = voxel_points(scan.coords_m3, 1, CARTESIAN)
    # Each kept point lies inside its voxel: the grid is plain (x, y, z) / delta.
    assert np.abs(centres - scan.points_m3).max() <= CARTESIAN.voxel_size / 2 + 1e-9
    offset_idx = cartesian_offset_m(CARTESIAN) / CARTESIAN.voxel_size
    expected = np.floor(scan.points_m3[:, :2] / CARTESIAN.voxel_size) + offset_idx
    assert np.abs(scan.coords_m3[:, :2] - expected).max() <= 1  # float rounding at edges
    radial = np.hypot(scan.points_m3[:, 0], scan.points_m3[:, 1])
    np.testing.assert_allclose(scan.features_m3[:, 0], radial, rtol=1e-5, atol=1e-4)


def test_cartesian_grid_is_not_a_shift_under_yaw():
    """A quarter turn re-grids a Cartesian scan; on the cylinder it is a shift of 256 bins."""
    scan = _scan()
    turned = scan.copy()
    turned[:, :3] = scan[:, :3] @ rot_z(math.pi / 2).T
    cyl = PreprocessConfig(phase_align=False, rectifier="none")
    a, b = preprocess_scan(scan, cyl), preprocess_scan(turned, cyl)
    shifted = a.coords_m3.copy()
    shifted[:, 0] = (shifted[:, 0] + 256) % 1024
    assert {tuple(c) for c in shifted} == {tuple(c) for c in b.coords_m3}
    cart = replace(CART_PRE, rectifier="none")
    ca, cb = preprocess_scan(scan, cart), preprocess_scan(turned, cart)
    assert {tuple(c) for c in ca.coords_m3} != {tuple(c) for c in cb.coords_m3}


def _seam_influence(projection: ProjectionConfig) -> float:
    """|d out(voxel at axis-0 index 0) / d in(voxel at the last index)| of the tiny encoder."""
    torch.manual_seed(0)
    model = LeaderNet(make_config("tiny", projection=projection)).eval()
    last = 1023 if projection.grid == "cylindrical" else 2 * 250  # the far end of axis 0
    coords = torch.tensor([[0, 10, 5], [last, 10, 5], [1, 10, 5], [last - 1, 10, 5]])
    feats = torch.rand(4, 3, requires_grad=True)
    out = model.encoder(model.make_input([coords], [feats]))
    first = int(torch.nonzero(out.coords[:, 1] == 0)[0])
    out.feats[first].sum().backward()
    return float(feats.grad[1].abs().sum())


def test_cylindrical_encoder_is_cyclic_and_the_cartesian_one_is_not():
    cartesian = replace(CARTESIAN, max_range=50.0)
    assert make_config("tiny", projection=cartesian).encoder.cyclic is False
    assert make_config("tiny").encoder.cyclic is True
    assert _seam_influence(ProjectionConfig()) > 1e-6  # neighbours across the seam
    assert _seam_influence(cartesian) == 0.0  # the control: 100 m apart, no path


def test_cartesian_configs_are_checked():
    with pytest.raises(ConfigError, match="grid"):
        ProjectionConfig(grid="spherical")
    with pytest.raises(ConfigError, match="phase_align"):
        PreprocessConfig(projection=CARTESIAN)
    with pytest.raises(ConfigError, match="cyclic"):
        replace(make_config("tiny"), projection=CARTESIAN)


@pytest.fixture(scope="module")
def fitted_cartesian():
    scan = _scan(columns=300)  # a sparse scan: ~3k voxels, fast steps
    model, center, _ = overfit_tiny([scan], [T_GT], CART_PRE, steps=60, lr=1e-2)
    return Relocalizer(model, center, CART_PRE), scan


def test_cartesian_model_fits_and_relocalizes(fitted_cartesian):
    reloc, scan = fitted_cartesian
    assert reloc.model.config.encoder.cyclic is False
    t_err, r_err = pose_error(reloc.predict(scan).pose, T_GT)
    assert t_err < 0.3 and r_err < 1.0, (t_err, r_err)


def test_pose_from_each_reliability_quartile(fitted_cartesian):
    reloc, scan = fitted_cartesian
    pred = reloc.predict(scan)
    groups = reliability_groups(pred.reliability, 4)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(pred.reliability)))
    assert pred.reliability[groups[0]].min() >= pred.reliability[groups[1]].max()
    t_best, _ = pose_error(reloc.solve_subset(pred, groups[0]), T_GT)
    assert t_best < 0.5
    # All points of the reliable half reproduce predict's own pose.
    np.testing.assert_allclose(reloc.solve_subset(pred, pred.selected), pred.pose, atol=1e-9)

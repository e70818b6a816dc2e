"""Augmentation: moved copies keep every point's world coordinate and are reproducible."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.data.augment import NO_AUGMENT, AugmentConfig, draw_motion, move_sensor
from leader.errors import ConfigError
from leader.geometry.se3 import make_pose, rot_z, transform


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 3), st.integers(0, 2**40), st.floats(-np.pi, np.pi))
def test_moved_copy_keeps_world_points(copy, timestamp, yaw):
    rng = np.random.default_rng(timestamp % 1000)
    xyzi = np.column_stack([rng.normal(0, 20, (50, 3)), rng.uniform(0, 1, 50)])
    pose = make_pose(rot_z(yaw), rng.normal(0, 1e5, 3))
    motion = draw_motion(AugmentConfig(), copy, timestamp)
    moved, moved_pose = move_sensor(xyzi, pose, motion)
    np.testing.assert_allclose(transform(moved_pose, moved[:, :3]), transform(pose, xyzi[:, :3]),
                               atol=1e-6)
    np.testing.assert_array_equal(moved[:, 3], xyzi[:, 3])


def test_motion_is_reproducible_and_spans_the_circle():
    cfg = AugmentConfig(xy_sigma_m=0.5, z_sigma_m=0.1)
    np.testing.assert_array_equal(draw_motion(cfg, 1, 7), draw_motion(cfg, 1, 7))
    motions = [draw_motion(cfg, 1, t) for t in range(400)]
    yaws = np.array([np.arctan2(m[1, 0], m[0, 0]) for m in motions])
    assert np.histogram(yaws, bins=4, range=(-np.pi, np.pi))[0].min() > 60  # whole circle
    shifts = np.array([m[:3, 3] for m in motions])
    assert 0.4 < shifts[:, :2].std() < 0.6 and 0.07 < shifts[:, 2].std() < 0.13
    flat = draw_motion(AugmentConfig(full_yaw=False), 1, 7)
    np.testing.assert_array_equal(flat[:3, :3], np.eye(3))


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError, match="copies"):
        AugmentConfig(copies=-1)
    for bad in ({"xy_sigma_m": -0.01}, {"z_sigma_m": -1e-9}):
        with pytest.raises(ConfigError, match="sigmas must be >= 0"):
            AugmentConfig(**bad)
    still = AugmentConfig(copies=0, xy_sigma_m=0.0, z_sigma_m=0.0)  # the bounds themselves
    np.testing.assert_array_equal(draw_motion(replace(still, full_yaw=False), 0, 3), np.eye(4))


def test_defaults_and_frozen_config():
    assert AugmentConfig() == NO_AUGMENT
    assert (NO_AUGMENT.copies, NO_AUGMENT.full_yaw, NO_AUGMENT.xy_sigma_m, NO_AUGMENT.z_sigma_m,
            NO_AUGMENT.seed) == (0, True, 0.5, 0.1, 0)
    with pytest.raises(FrozenInstanceError):
        NO_AUGMENT.copies = 2  # type: ignore[misc]


def test_motion_offsets_are_centred_on_the_recorded_sensor():
    shifts = np.array([draw_motion(AugmentConfig(), 0, t)[:3, 3] for t in range(400)])
    assert np.abs(shifts[:, :2].mean(axis=0)).max() < 0.1  # 0.5 m std / sqrt(400) = 0.025
    assert abs(shifts[:, 2].mean()) < 0.03


def test_motion_seed_takes_every_timestamp_modulo_2_pow_63():
    cfg = AugmentConfig()
    # a negative timestamp is a valid seed: it wraps onto t + 2^63
    np.testing.assert_array_equal(draw_motion(cfg, 0, -5), draw_motion(cfg, 0, 2**63 - 5))
    # timestamps a few units apart are different draws
    assert not np.allclose(draw_motion(cfg, 0, 7), draw_motion(cfg, 0, 7 + 126))
    assert not np.allclose(draw_motion(cfg, 0, 7), draw_motion(cfg, 1, 7))
    assert not np.allclose(draw_motion(cfg, 0, 7), draw_motion(replace(cfg, seed=1), 0, 7))


def test_prepare_samples_adds_cached_copies(tmp_path):
    from leader.data.learning import prepare_samples, preprocess_config_for, scene_center
    from leader.data.sequence import sequence_frames
    from leader.data.specs import load_spec
    from synth.output.generate import generate, make_config

    generate(make_config("nclt-tiny", 0, max_frames=2), tmp_path / "data", progress=False)
    spec = load_spec("synthetic-nclt")
    pre = preprocess_config_for(spec)
    frames = sequence_frames(spec, tmp_path / "data", "2030-01-15")
    center = scene_center(np.stack([f.pose_44 for f in frames]), 100.0, "mean")
    aug = AugmentConfig(copies=2)
    first = prepare_samples(frames, spec, pre, center, 16, tmp_path / "cache", False, aug)
    assert len(first) == 3 * len(frames)
    again = prepare_samples(frames, spec, pre, center, 16, tmp_path / "cache", False, aug)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.targets_k3, b.targets_k3)
    original, copy = first[0], first[1]
    assert not np.array_equal(original.coords_m3[:100], copy.coords_m3[:100])
    # the same world seen from a moved sensor: the targets cover the same place
    assert np.linalg.norm(original.targets_k3.mean(0) - copy.targets_k3.mean(0)) < 3.0

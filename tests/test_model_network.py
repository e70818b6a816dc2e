"""The network's shape against the paper's description, and its scalings and input checks.

The parameter counts below are written out from the supplementary "Detailed Encoder
Architecture" and eq. mhms by hand (kernel volumes, widths, norms), not read from the modules,
so a width, kernel or block count that drifts from the paper changes them.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from leader.config import ProjectionConfig
from leader.errors import ConfigError
from leader.model import LeaderNet, make_config
from leader.model.encoder import EncoderConfig, RPGEncoder
from leader.model.network import PRESETS, batch_scans
from leader.model.regressor import RegressorConfig
from leader.sparse import SparseConv, SparseConvTranspose, SparseMaxPool
from tests import scenes


def _bn(c: int) -> int:
    return 2 * c  # scale and shift (BatchNorm and LayerNorm alike)


def _residual(cin: int, cout: int) -> int:
    """Two k3 convolutions (27 taps, no bias), two norms, a projected skip if widths differ."""
    skip = 0 if cin == cout else cin * cout + _bn(cout)
    return 27 * cin * cout + _bn(cout) + 27 * cout * cout + _bn(cout) + skip


def _encoder_params(cfg: EncoderConfig) -> int:
    # Stem: residual FC layers (Linear with bias, BatchNorm, a bias-free linear skip).
    total, width = 0, cfg.in_channels
    for c in cfg.stem_channels:
        total += width * c + c + _bn(c) + width * c
        width = c
    # Stages 1-5: a k2 convolution (8 taps) beside a max-pool, concatenated, then the blocks.
    for c in cfg.stage_channels:
        total += 8 * width * c + _bn(c)
        total += _residual(width + c, c) + (cfg.blocks_per_stage - 1) * _residual(c, c)
        skip, width = width, c
    # Stage 6: k2 transposed conv to out_channels, concat with stage 4, linear fusion, blocks.
    out = cfg.out_channels
    total += 8 * width * out + _bn(out) + (out + skip) * out + _bn(out)
    return total + cfg.blocks_per_stage * _residual(out, out)


def _regressor_params(cin: int, cfg: RegressorConfig) -> int:
    n, k = cfg.width, cfg.heads
    inp = 0 if cin == n else cin * n + n
    layer = (n * n + n + _bn(n)) + (n * k * n + k * n + _bn(k * n)) + _bn(n)
    head = n * n + n + _bn(n) + n * 4 + 4
    return inp + cfg.layers * layer + head


# A shape of neither preset: three stem layers, three blocks a stage, a projected regressor input.
ODD = dataclasses.replace(
    PRESETS["tiny"], encoder=EncoderConfig(stem_channels=(8, 12, 16), stage_channels=(
        16, 16, 24, 32, 40), out_channels=48, blocks_per_stage=3),
    regressor=RegressorConfig(width=32, heads=3, layers=2))


@pytest.mark.parametrize("cfg", [*PRESETS.values(), ODD], ids=[*PRESETS, "odd"])
def test_parameter_counts_follow_the_papers_architecture(cfg):
    net = LeaderNet(cfg)
    count = sum(p.numel() for p in net.encoder.parameters())
    assert count == _encoder_params(cfg.encoder)
    count = sum(p.numel() for p in net.regressor.parameters())
    assert count == _regressor_params(cfg.encoder.out_channels, cfg.regressor)
    assert net.num_parameters() == _encoder_params(cfg.encoder) + _regressor_params(
        cfg.encoder.out_channels, cfg.regressor)


def test_the_defaults_are_the_papers_network():
    # Supplementary "Detailed Encoder Architecture" and the authors' code (stage widths,
    # LeakyReLU slope; ../shared/reference/NOTES.md): 3 -> 16 -> 32, stride 16, 512 channels.
    enc, reg = EncoderConfig(), RegressorConfig()
    assert (enc.in_channels, enc.stem_channels, enc.stage_channels, enc.out_channels) == (
        3, (16, 32), (32, 64, 128, 256, 384), 512)
    assert (enc.blocks_per_stage, enc.stage5_dilation, enc.fusion_dilation, enc.total_stride,
            enc.negative_slope, enc.cyclic, enc.dropout) == (2, 2, 2, 16, 0.01, True, 0.0)
    assert (reg.width, reg.heads, reg.layers, reg.negative_slope) == (512, 4, 5, 0.01)
    # 67.84 M (BENCHMARKS.md, "The `full` network"; the paper's count is 69.67 M).
    assert round(LeaderNet(make_config("full")).num_parameters() / 1e6, 2) == 67.84
    with pytest.raises(dataclasses.FrozenInstanceError):
        enc.cyclic = False  # configs are values: a model's shape cannot change under it


def _layers(module: torch.nn.Module, kind: type) -> list:
    return [(m.kernel_size, m.stride, m.dilation, m.cyclic) for m in module.modules()
            if isinstance(m, kind)]


def test_stage_kernels_strides_and_dilations_are_the_papers():
    enc = RPGEncoder(EncoderConfig())
    # Stages 1-4: k2 s2 d1 convolution and pool, then two k3 s1 d1 blocks.
    for stage in enc.down:
        assert _layers(stage.conv, SparseConv) == [(2, 2, 1, True)]
        assert _layers(stage, SparseMaxPool) == [(2, 2, 1, True)]
        assert _layers(stage.blocks, SparseConv) == [(3, 1, 1, True)] * 4
    # Stage 5: stride 1, dilation 2, so the resolution stays at stride 16.
    assert _layers(enc.context.conv, SparseConv) == [(2, 1, 2, True)]
    assert _layers(enc.context, SparseMaxPool) == [(2, 1, 2, True)]
    assert _layers(enc.context.blocks, SparseConv) == [(3, 1, 2, True)] * 4
    # Stage 6: k2 s1 d1 transposed convolution, then two k3 d2 blocks.
    assert _layers(enc.fusion.up, SparseConvTranspose) == [(2, 1, 1, True)]
    assert _layers(enc.fusion.blocks, SparseConv) == [(3, 1, 2, True)] * 4
    assert len(enc.down) == 4
    flat = RPGEncoder(dataclasses.replace(EncoderConfig(), cyclic=False))
    assert {c for *_, c in _layers(flat, SparseConv) + _layers(flat, SparseMaxPool)} == {False}


@pytest.fixture(scope="module")
def small_scan():
    return scenes.voxelize_cylindrical(scenes.scan(seed=3, columns=120), max_radius=40.0)


def _run(net: LeaderNet, coords, feats):
    with torch.no_grad():
        return net(net.make_input([torch.from_numpy(coords)], [torch.from_numpy(feats)]))


def test_the_output_is_at_stride_16_on_the_stride_grid(small_scan):
    coords, feats = small_scan
    torch.manual_seed(0)
    out = _run(LeaderNet(make_config("tiny")).eval(), coords, feats)
    assert out.stride == 16
    cells = {tuple(c) for c in (torch.from_numpy(coords) // 16).tolist()}
    assert {tuple(c) for c in (out.coords_m4[:, 1:] // 16).tolist()} == cells
    assert out.xyz_m3.shape == (len(cells), 3) and out.u_m.shape == (len(cells),)
    assert out.features_mc.shape == (len(cells), 64)


def test_the_input_scale_brings_every_feature_to_order_one(small_scan):
    _, feats = small_scan  # a 40 m scan: r_xy 3-40 m, z -2-8 m, intensity 0.2-0.8
    peak_c = abs(feats * torch.tensor(EncoderConfig().input_scale).numpy()).max(axis=0)
    assert ((peak_c > 0.5) & (peak_c <= 1.0)).all(), peak_c


def test_the_stem_sees_the_features_times_the_input_scale(small_scan):
    coords, feats = small_scan
    torch.manual_seed(0)
    net = LeaderNet(make_config("tiny")).eval()
    plain = dataclasses.replace(net.config.encoder, input_scale=(1.0, 1.0, 1.0))
    twin = LeaderNet(dataclasses.replace(net.config, encoder=plain)).eval()
    twin.load_state_dict(net.state_dict() | {"encoder.input_scale": torch.ones(3)})
    scaled = feats * torch.tensor(net.config.encoder.input_scale).numpy()
    a, b = _run(net, coords, feats), _run(twin, coords, scaled.astype(feats.dtype))
    torch.testing.assert_close(a.features_mc, b.features_mc)
    assert not torch.allclose(_run(twin, coords, feats).features_mc, a.features_mc)


def test_scene_coordinates_are_in_units_of_the_coordinate_scale(small_scan):
    coords, feats = small_scan
    torch.manual_seed(0)
    net = LeaderNet(make_config("tiny")).eval()
    big = LeaderNet(make_config("tiny", coordinate_scale=20.0)).eval()
    big.load_state_dict(net.state_dict())
    a, b = _run(net, coords, feats), _run(big, coords, feats)
    torch.testing.assert_close(b.xyz_m3, 20.0 * a.xyz_m3)
    torch.testing.assert_close(b.u_m, a.u_m)
    torch.testing.assert_close(b.features_mc, a.features_mc)


def test_dropout_acts_in_training_only_and_adds_no_weights(small_scan):
    coords, feats = small_scan
    torch.manual_seed(0)
    net = LeaderNet(make_config("tiny"))
    drop = dataclasses.replace(net.config.encoder, dropout=0.5)
    twin = LeaderNet(dataclasses.replace(net.config, encoder=drop))
    twin.load_state_dict(net.state_dict())  # the same weights: dropout has none
    drops = [m for m in twin.modules() if isinstance(m, torch.nn.Dropout)]
    assert len(drops) == 6 and all(m.p == 0.5 for m in drops)  # one per residual block
    a, b = _run(net.eval(), coords, feats), _run(twin.eval(), coords, feats)
    torch.testing.assert_close(b.xyz_m3, a.xyz_m3, rtol=0, atol=0)
    torch.testing.assert_close(b.u_m, a.u_m, rtol=0, atol=0)
    # In training mode it drops features: the outputs differ, and differ between two draws.
    torch.manual_seed(1)
    a, b = _run(net.train(), coords, feats), _run(twin.train(), coords, feats)
    c = _run(twin, coords, feats)
    assert not torch.allclose(a.features_mc, b.features_mc)
    assert not torch.allclose(b.features_mc, c.features_mc)
    for bad in (-0.1, 1.0):
        with pytest.raises(ConfigError, match=r"encoder\.dropout: expected in \[0, 1\)"):
            EncoderConfig(dropout=bad)


def test_a_training_run_builds_its_preset_with_its_dropout():
    from leader.train import TrainConfig
    from leader.train.trainer import network_config

    grid = ProjectionConfig(voxel_size=0.3, azimuth_bins=672)
    config = TrainConfig(preset="tiny", coordinate_scale=20.0, dropout=0.2)
    net = network_config(config, grid)
    assert net == dataclasses.replace(
        make_config("tiny", coordinate_scale=20.0, projection=grid),
        encoder=dataclasses.replace(PRESETS["tiny"].encoder, dropout=0.2))
    assert network_config(TrainConfig(preset="tiny"), grid) == make_config("tiny",
                                                                            projection=grid)
    with pytest.raises(ConfigError, match=r"dropout must be in \[0, 1\)"):
        TrainConfig(dropout=1.0)


def test_the_tiny_preset_is_the_one_every_cpu_number_was_measured_on():
    # BENCHMARKS.md's learning results are all on this shape (0.660 M parameters).
    tiny = PRESETS["tiny"]
    assert (tiny.encoder.stem_channels, tiny.encoder.stage_channels, tiny.encoder.out_channels,
            tiny.encoder.blocks_per_stage) == ((8, 16), (16, 16, 24, 32, 48), 64, 1)
    assert (tiny.regressor.width, tiny.regressor.heads, tiny.regressor.layers) == (64, 4, 2)
    assert round(LeaderNet(tiny).num_parameters() / 1e6, 3) == 0.660
    assert make_config("tiny") == tiny and make_config("tiny").encoder.cyclic
    with pytest.raises(dataclasses.FrozenInstanceError):
        tiny.coordinate_scale = 2.0


def test_batches_of_kept_scan_spaces_match_batches_built_afresh(small_scan):
    coords, feats = small_scan
    half = len(coords) // 2
    scans = [(coords[:half], feats[:half]), (coords[half:], feats[half:])]
    torch.manual_seed(0)
    net = LeaderNet(make_config("tiny")).eval()
    space = net.scan_space(torch.from_numpy(scans[1][0]))
    assert space.batch_size == 1
    assert torch.equal(space.coords(1)[:, 1:].sort(dim=0).values,
                       torch.from_numpy(scans[1][0]).sort(dim=0).values)
    spaces = [net.scan_space(torch.from_numpy(c)) for c, _ in scans]
    kept = net.make_batch(spaces, [torch.from_numpy(f) for _, f in scans])
    fresh = net.make_input([torch.from_numpy(c) for c, _ in scans],
                           [torch.from_numpy(f) for _, f in scans])
    assert kept.stride == fresh.stride == 1
    assert torch.equal(kept.coords, fresh.coords) and torch.equal(kept.feats, fresh.feats)
    with torch.no_grad():
        a, b = net(kept), net(fresh)
    torch.testing.assert_close(a.xyz_m3, b.xyz_m3)
    assert torch.equal(a.batch_index, a.coords_m4[:, 0])
    assert set(a.batch_index.tolist()) == {0, 1}


def test_batch_scans_prefixes_each_scan_with_its_index():
    coords = [torch.tensor([[5, 1, 2], [7, 0, 0]]), torch.tensor([[3, 4, 1]])]
    feats = [torch.ones(2, 3), 2 * torch.ones(1, 3)]
    x = batch_scans(coords, feats, 64, True, "cpu", torch.float32)
    rows = {tuple(c): f for c, f in zip(x.coords.tolist(), x.feats[:, 0].tolist(), strict=True)}
    assert rows == {(0, 5, 1, 2): 1.0, (0, 7, 0, 0): 1.0, (1, 3, 4, 1): 2.0}


def test_bad_shapes_are_refused_with_the_field():
    with pytest.raises(ConfigError, match="azimuth_bins=100 must be a multiple of the "
                                          "encoder stride 16"):
        make_config("tiny", projection=ProjectionConfig(azimuth_bins=100))
    make_config("tiny", projection=ProjectionConfig(azimuth_bins=112))  # 7 x 16 is fine
    with pytest.raises(ConfigError, match="preset: expected one of"):
        make_config("huge")
    cart = ProjectionConfig(grid="cartesian")
    assert make_config("tiny", projection=cart).encoder.cyclic is False
    assert make_config("tiny", projection=cart).encoder.stage_channels == (
        PRESETS["tiny"].encoder.stage_channels)
    with pytest.raises(ConfigError, match=r"encoder\.cyclic: the cartesian grid needs"):
        dataclasses.replace(PRESETS["tiny"], projection=cart)

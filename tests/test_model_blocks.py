"""The encoder's blocks (leader.model.blocks): each path checked apart from the others.

The residual block's skip path is isolated by zeroing its second convolution: what is left is
known in closed form (LeakyReLU of the skip plus the BatchNorm bias).
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from leader.model.blocks import ConvBNAct, FCBlock, ResidualBlock
from leader.sparse import SparseTensor

SLOPE = 0.2


def _tensor(channels: int, n: int = 60, seed: int = 0) -> SparseTensor:
    g = torch.Generator().manual_seed(seed)
    coords = torch.unique(torch.randint(0, 12, (n, 3), generator=g), dim=0)
    coords_n4 = torch.cat([torch.zeros(len(coords), 1, dtype=torch.int64), coords], dim=1)
    feats = torch.randn(len(coords), channels, generator=g)
    return SparseTensor.from_coords(coords_n4, feats, period=12)


def _bn_train(x: torch.Tensor, bn: torch.nn.BatchNorm1d) -> torch.Tensor:
    return F.batch_norm(x, None, None, bn.weight, bn.bias, training=True, eps=bn.eps)


def test_fc_block_is_linear_bn_act_plus_a_linear_skip():
    torch.manual_seed(0)
    block = FCBlock(5, 7, SLOPE).train()
    x = _tensor(5)
    lin, bn, _ = block.main
    expected = F.leaky_relu(_bn_train(F.linear(x.feats, lin.weight, lin.bias), bn), SLOPE) \
        + x.feats @ block.skip.weight.T
    out = block(x)
    torch.testing.assert_close(out.feats, expected)
    assert out.space is x.space and block.skip.bias is None


def _zero_second_conv(block: ResidualBlock, beta: float) -> None:
    assert block.conv2.bias is None  # the BatchNorm after it carries the bias
    with torch.no_grad():
        block.conv2.weight.zero_()
        block.norm2.module.bias.fill_(beta)


def test_residual_block_adds_its_input_when_the_widths_match():
    torch.manual_seed(0)
    block = ResidualBlock(6, 6, slope=SLOPE).train()
    assert block.skip is None
    x = _tensor(6)
    _zero_second_conv(block, beta=0.3)
    # conv2 gives 0 everywhere; train-mode BatchNorm of a constant is its bias
    torch.testing.assert_close(block(x).feats, F.leaky_relu(x.feats + 0.3, SLOPE))


def test_residual_block_projects_its_skip_when_the_widths_differ():
    torch.manual_seed(0)
    block = ResidualBlock(4, 6, slope=SLOPE).train()
    x = _tensor(4)
    _zero_second_conv(block, beta=0.0)
    lin, bn = block.skip[0].module, block.skip[1].module
    assert lin.bias is None
    expected = F.leaky_relu(_bn_train(x.feats @ lin.weight.T, bn), SLOPE)
    torch.testing.assert_close(block(x).feats, expected)


def test_residual_block_convolution_path_counts():
    torch.manual_seed(0)
    block = ResidualBlock(6, 6, slope=SLOPE).train()
    x = _tensor(6)
    assert not torch.allclose(block(x).feats, F.leaky_relu(x.feats, SLOPE), atol=1e-3)


@pytest.mark.parametrize("cyclic", [True, False])
def test_conv_bn_act_passes_its_settings_on(cyclic):
    layer = ConvBNAct(3, 5, kernel=3, stride=1, dilation=2, slope=SLOPE, cyclic=cyclic)
    conv, bn, act = layer
    assert (conv.kernel_size, conv.stride, conv.dilation, conv.cyclic) == (3, 1, 2, cyclic)
    assert bn.module.num_features == 5 and act.module.negative_slope == SLOPE
    block = ResidualBlock(3, 5, dilation=2, slope=SLOPE, cyclic=cyclic)
    assert block.conv2.dilation == 2 and block.conv2.cyclic == cyclic
    assert block.act.module.negative_slope == SLOPE
    defaults = ConvBNAct(3, 5, kernel=2)
    assert (defaults[0].stride, defaults[0].dilation, defaults[0].cyclic) == (1, 1, True)
    assert defaults[2].module.negative_slope == 0.01


def test_residual_block_defaults_are_the_papers_k3_cyclic_blocks():
    block = ResidualBlock(3, 5)
    for conv in (block.conv1[0], block.conv2):
        assert (conv.kernel_size, conv.stride, conv.dilation, conv.cyclic) == (3, 1, 1, True)
    assert block.conv1[2].module.negative_slope == 0.01 == block.act.module.negative_slope

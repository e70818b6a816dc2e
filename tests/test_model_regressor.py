"""The multi-head max regressor (paper sec. 3.2, eq. mhms) against a hand-written forward."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import pytest
import torch
import torch.nn.functional as F

from leader.model.regressor import MultiHeadMaxLayer, MultiHeadMaxRegressor, RegressorConfig

SMALL = RegressorConfig(width=8, heads=3, layers=2, negative_slope=0.2)


def _ln(x: torch.Tensor, norm: torch.nn.LayerNorm) -> torch.Tensor:
    return F.layer_norm(x, (x.shape[-1],), norm.weight, norm.bias, norm.eps)


def _layer_by_hand(layer: MultiHeadMaxLayer, f_nc: torch.Tensor, slope: float) -> torch.Tensor:
    """F' = LReLU(LN(F + max_k Reshape_{N x k}(LN(W_d pre(F) + b_d)))), heads of one channel
    adjacent (the public code's view as (width, heads))."""
    pre_lin, pre_norm = layer.pre[0], layer.pre[1]
    pre = F.leaky_relu(_ln(F.linear(f_nc, pre_lin.weight, pre_lin.bias), pre_norm), slope)
    wide = _ln(F.linear(pre, layer.expand.weight, layer.expand.bias), layer.expand_norm)
    width = f_nc.shape[1]
    heads = wide.shape[1] // width
    best = torch.stack([wide[:, c * heads:(c + 1) * heads].max(dim=1).values
                        for c in range(width)], dim=1)
    return F.leaky_relu(_ln(f_nc + best, layer.post[0]), slope)


def _randomise_norms(module: torch.nn.Module) -> None:
    """LayerNorm affine parameters off their (1, 0) initialisation, so that each one counts."""
    g = torch.Generator().manual_seed(1)
    for m in module.modules():
        if isinstance(m, torch.nn.LayerNorm):
            with torch.no_grad():
                m.weight.copy_(1 + 0.3 * torch.randn(m.weight.shape, generator=g))
                m.bias.copy_(0.3 * torch.randn(m.bias.shape, generator=g))
            m.eps = 1e-5


def test_regressor_is_eq_mhms_block_by_block():
    torch.manual_seed(0)
    reg = MultiHeadMaxRegressor(5, SMALL)
    _randomise_norms(reg)
    f_nc = torch.randn(11, 5)
    x = F.linear(f_nc, reg.inp.weight, reg.inp.bias)  # 5 input channels -> width 8
    for layer in reg.layers:
        x = _layer_by_hand(layer, x, SMALL.negative_slope)
    lin1, norm, _, lin2 = reg.head
    expected = F.linear(F.leaky_relu(_ln(F.linear(x, lin1.weight, lin1.bias), norm),
                                     SMALL.negative_slope), lin2.weight, lin2.bias)
    out = reg(f_nc)
    assert out.shape == (11, 4)  # x, y, z and the reliability u
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    assert len(reg.layers) == SMALL.layers and reg.layers[0].heads == SMALL.heads


def test_a_width_input_needs_no_projection():
    reg = MultiHeadMaxRegressor(SMALL.width, SMALL)
    assert isinstance(reg.inp, torch.nn.Identity)
    assert isinstance(MultiHeadMaxRegressor(SMALL.width + 1, SMALL).inp, torch.nn.Linear)


def test_defaults_are_the_public_codes_and_frozen():
    cfg = RegressorConfig()
    assert (cfg.width, cfg.heads, cfg.layers, cfg.negative_slope) == (512, 4, 5, 0.01)
    with pytest.raises(FrozenInstanceError):
        cfg.width = 2  # type: ignore[misc]


def test_initialisation_is_kaiming_uniform_with_zero_biases():
    torch.manual_seed(0)
    reg = MultiHeadMaxRegressor(64, RegressorConfig(width=64, heads=4, layers=1,
                                                    negative_slope=0.01))
    linears = [m for m in reg.modules() if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 4  # pre, expand, the head's two; inp is the identity
    gain = math.sqrt(2.0 / (1 + 0.01**2))
    for m in linears:
        bound = gain * math.sqrt(3.0 / m.weight.shape[1])
        assert m.weight.abs().max() <= bound
        assert m.weight.abs().max() > 0.9 * bound  # uniform over the whole bound, not narrower
        assert torch.count_nonzero(m.bias) == 0

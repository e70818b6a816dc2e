"""The optimizer: Adam by default (paper sec. 4.1); AdamW's decoupled decay, when asked for,
shrinks the kernels and matrices and leaves the norms' scales and the biases alone."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from leader.errors import ConfigError
from leader.model import LeaderNet, make_config
from leader.train import TrainConfig
from leader.train.trainer import make_optimizer

CONFIG = TrainConfig(preset="tiny", lr=2e-3)


def test_no_decay_is_the_papers_adam():
    opt = make_optimizer(LeaderNet(make_config("tiny")), CONFIG)
    assert type(opt) is torch.optim.Adam
    assert opt.param_groups[0]["lr"] == 2e-3 and opt.param_groups[0]["weight_decay"] == 0


def test_a_negative_decay_is_refused():
    with pytest.raises(ConfigError, match="weight_decay must be >= 0"):
        dataclasses.replace(CONFIG, weight_decay=-0.1)


def test_decay_shrinks_only_the_kernels_and_matrices_by_lr_times_decay():
    model = LeaderNet(make_config("tiny"))
    config = dataclasses.replace(CONFIG, weight_decay=0.25)
    opt = make_optimizer(model, config)
    assert type(opt) is torch.optim.AdamW
    named = dict(model.named_parameters())
    before = {n: p.detach().clone() for n, p in named.items()}
    # A zero gradient makes Adam's own update zero: what moves is the decay alone.
    for p in model.parameters():
        p.grad = torch.zeros_like(p)
    opt.step()
    shrink = 1 - config.lr * config.weight_decay
    decayed = [n for n, p in named.items() if p.ndim >= 2]
    kept = [n for n, p in named.items() if p.ndim < 2]
    assert "regressor.head.3.weight" in decayed  # the output matrix
    assert any(n.endswith("module.weight") and named[n].ndim == 1 for n in kept)  # BN scales
    for n in decayed:
        torch.testing.assert_close(named[n].detach(), before[n] * shrink, rtol=1e-6, atol=0)
    for n in kept:
        assert torch.equal(named[n].detach(), before[n]), n
    assert len(decayed) + len(kept) == len(named) and decayed and kept

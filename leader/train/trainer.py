"""The training loop (paper sec. 4.1 settings as defaults: Adam, lr 1e-3, StepLR gamma 0.9 per
epoch, batch 25, 50 epochs, seed 20).

The loop takes a config dataclass and prepared samples, never CLI options. Its state is saved
atomically after every epoch (and every ``checkpoint_every`` steps), so an interrupted run
resumes where it stopped; the resolved config is written next to the results.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from leader.checkpoint import save_checkpoint
from leader.config import to_dict
from leader.data.learning import TrainingSample
from leader.errors import ConfigError
from leader.io import atomic_path, atomic_write_text
from leader.loss import get_loss
from leader.model import LeaderNet, make_config
from leader.preprocess import PreprocessConfig

STATE_FILE = "train_state.pt"
MODEL_FILE = "model.pt"


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run."""

    preset: str = "full"
    loss: str = "trr"
    epochs: int = 50
    batch_size: int = 25
    lr: float = 1e-3
    lr_gamma: float = 0.9
    seed: int = 20
    coordinate_scale: float = 1.0
    device: str = "cpu"
    max_steps: int = 0  # stop after this many optimizer steps (0: run all epochs)
    checkpoint_every: int = 0  # also save the state every this many steps (0: per epoch)

    def __post_init__(self) -> None:
        get_loss(self.loss)
        if self.batch_size < 1 or self.epochs < 1 or not self.lr > 0:
            raise ConfigError("batch_size, epochs must be >= 1 and lr > 0")


@dataclass
class TrainResult:
    model: LeaderNet
    checkpoint: Path
    losses: list[float] = field(default_factory=list)
    steps: int = 0


def _batches(n: int, batch_size: int, seed: int, epoch: int) -> list[np.ndarray]:
    """Shuffled batches of an epoch; the order depends only on (seed, epoch), so resume works."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    return [order[i:i + batch_size] for i in range(0, n, batch_size)]


def _step(model: LeaderNet, samples: list[TrainingSample], loss_name: str) -> torch.Tensor:
    """One forward pass and the mean per-scan loss of a batch."""
    x = model.make_input([torch.from_numpy(s.coords_m3) for s in samples],
                         [torch.from_numpy(s.features_m3) for s in samples])
    out = model(x)
    gt_k3 = torch.from_numpy(np.concatenate([s.targets_k3 for s in samples])).to(out.xyz_m3)
    if out.xyz_m3.shape[0] != gt_k3.shape[0]:
        raise RuntimeError("encoder output voxels do not match the prepared targets")
    per_scan = get_loss(loss_name).fn(out.xyz_m3, gt_k3, out.u_m, out.batch_index,
                                      len(samples))
    return per_scan.mean()


@dataclass
class _Progress:
    """Where a run stands: epoch, batches done in it, optimizer steps, loss history."""

    epoch: int = 0
    batch: int = 0
    step: int = 0
    losses: list[float] = field(default_factory=list)


def _save_state(out: Path, model, opt, sched, p: _Progress) -> None:
    state = {"model": model.state_dict(), "optimizer": opt.state_dict(),
             "scheduler": sched.state_dict(), "epoch": p.epoch, "batch": p.batch,
             "step": p.step, "losses": p.losses}
    with atomic_path(out / STATE_FILE) as tmp:
        torch.save(state, tmp)


def _restore(out: Path, model, opt, sched) -> _Progress:
    path = out / STATE_FILE
    if not path.is_file():
        return _Progress()
    state = torch.load(path, map_location=model.device, weights_only=True)
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["scheduler"])
    return _Progress(int(state["epoch"]), int(state["batch"]), int(state["step"]),
                     list(state["losses"]))


def train(config: TrainConfig, samples: list[TrainingSample], preprocess: PreprocessConfig,
          scene_center: np.ndarray, out_dir: str | os.PathLike[str], progress: bool = True
          ) -> TrainResult:
    """Train (or resume training) a LeaderNet on prepared samples; returns the final model."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "train_config.json", json.dumps(to_dict(config), indent=2))
    torch.manual_seed(config.seed)
    model = LeaderNet(make_config(config.preset, coordinate_scale=config.coordinate_scale,
                                  projection=preprocess.projection))
    model.to(config.device).train()
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=config.lr_gamma)
    p = _restore(out, model, opt, sched)
    while p.epoch < config.epochs and not _finished(config, p):
        _run_epoch(config, model, opt, sched, samples, p, out, progress)
        if p.batch == len(_batches(len(samples), config.batch_size, config.seed, p.epoch)):
            p.epoch, p.batch = p.epoch + 1, 0
            sched.step()
        _save_state(out, model, opt, sched, p)
    save_checkpoint(out / MODEL_FILE, model, preprocess, scene_center,
                    {"train": to_dict(config), "steps": p.step})
    return TrainResult(model.eval(), out / MODEL_FILE, p.losses, p.step)


def _finished(config: TrainConfig, p: _Progress) -> bool:
    return bool(config.max_steps) and p.step >= config.max_steps


def _run_epoch(config: TrainConfig, model, opt, sched, samples, p: _Progress, out: Path,
               progress: bool) -> None:
    """Optimizer steps of the rest of epoch ``p.epoch``, updating ``p`` in place."""
    batches = _batches(len(samples), config.batch_size, config.seed, p.epoch)
    bar = tqdm(batches[p.batch:], desc=f"epoch {p.epoch + 1}/{config.epochs}", unit="batch",
               disable=not progress)
    for idx in bar:
        loss = _step(model, [samples[i] for i in idx], config.loss)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        p.batch, p.step = p.batch + 1, p.step + 1
        p.losses.append(float(loss.detach()))
        bar.set_postfix(loss=f"{p.losses[-1]:.3f}")
        if config.checkpoint_every and p.step % config.checkpoint_every == 0:
            _save_state(out, model, opt, sched, p)
        if _finished(config, p):
            break

"""The training loop (paper sec. 4.1 settings as defaults: Adam, lr 1e-3, StepLR gamma 0.9 per
epoch, batch 25, 50 epochs, seed 20).

The loop takes a config dataclass and prepared samples, never CLI options. Its state is saved
atomically after every epoch (and every ``checkpoint_every`` steps), so an interrupted run
resumes where it stopped; the resolved config is written next to the results.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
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
from leader.runtime import tune_cpu_allocator
from leader.sparse import CoordinateSpace
from leader.train.schedule import SCHEDULES, Schedule, make_schedule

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
    lr_gamma: float = 0.9  # per epoch, schedule "step"
    schedule: str = "step"  # "step" (paper) | "cosine" (leader.train.schedule)
    warmup_steps: int = 0  # schedule "cosine": linear warm-up
    final_lr_ratio: float = 0.0  # schedule "cosine": lr at the last step / lr
    seed: int = 20
    coordinate_scale: float = 1.0
    device: str = "cpu"
    max_steps: int = 0  # stop after this many optimizer steps (0: run all epochs)
    reuse_maps: bool = True  # keep every scan's neighbour maps in memory across epochs
    checkpoint_every: int = 0  # also save the state every this many steps (0: per epoch)

    def __post_init__(self) -> None:
        get_loss(self.loss)
        if self.batch_size < 1 or self.epochs < 1 or not self.lr > 0:
            raise ConfigError("batch_size, epochs must be >= 1 and lr > 0")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"schedule: expected one of {SCHEDULES}, got {self.schedule!r}")
        if self.warmup_steps < 0 or not 0 <= self.final_lr_ratio <= 1:
            raise ConfigError("warmup_steps must be >= 0 and final_lr_ratio in [0, 1]")

    def total_steps(self, num_samples: int) -> int:
        """Optimizer steps of the whole run on ``num_samples`` scans."""
        steps = self.epochs * -(-num_samples // self.batch_size)
        return min(steps, self.max_steps) if self.max_steps else steps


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


class ScanSpaces:
    """One coordinate space per training scan, kept so its neighbour maps are built once."""

    def __init__(self, model: LeaderNet, samples: list[TrainingSample], keep: bool) -> None:
        self.model, self.samples, self.keep = model, samples, keep
        self._spaces: dict[int, CoordinateSpace] = {}

    def __getitem__(self, i: int) -> CoordinateSpace:
        if i in self._spaces:
            return self._spaces[i]
        space = self.model.scan_space(torch.from_numpy(self.samples[i].coords_m3))
        if self.keep:
            self._spaces[i] = space
        return space


def _step(model: LeaderNet, samples: list[TrainingSample], loss_name: str,
          spaces: list[CoordinateSpace] | None = None) -> torch.Tensor:
    """One forward pass and the mean per-scan loss of a batch."""
    feats = [torch.from_numpy(s.features_m3) for s in samples]
    x = (model.make_batch(spaces, feats) if spaces is not None else
         model.make_input([torch.from_numpy(s.coords_m3) for s in samples], feats))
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


Monitor = Callable[[int, float, LeaderNet], None]
"""Called every ``monitor_every`` steps with (step, training seconds so far, model)."""


@dataclass
class _Run:
    """Everything one training run's loop touches."""

    config: TrainConfig
    model: LeaderNet
    opt: torch.optim.Optimizer
    sched: Schedule
    samples: list[TrainingSample]
    spaces: ScanSpaces
    out: Path
    progress: bool
    monitor: Monitor | None = None
    monitor_every: int = 0
    seconds: float = 0.0  # optimizer-step time, without the monitor's

    def save(self, p: _Progress) -> None:
        _save_state(self.out, self.model, self.opt, self.sched.scheduler, p)


def train(config: TrainConfig, samples: list[TrainingSample], preprocess: PreprocessConfig,
          scene_center: np.ndarray, out_dir: str | os.PathLike[str], progress: bool = True,
          monitor: Monitor | None = None, monitor_every: int = 0) -> TrainResult:
    """Train (or resume training) a LeaderNet on prepared samples; returns the final model."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tune_cpu_allocator()
    atomic_write_text(out / "train_config.json", json.dumps(to_dict(config), indent=2))
    torch.manual_seed(config.seed)
    model = LeaderNet(make_config(config.preset, coordinate_scale=config.coordinate_scale,
                                  projection=preprocess.projection))
    model.to(config.device).train()
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    sched = make_schedule(config.schedule, opt, gamma=config.lr_gamma,
                          total_steps=config.total_steps(len(samples)),
                          warmup_steps=config.warmup_steps, final_ratio=config.final_lr_ratio)
    p = _restore(out, model, opt, sched.scheduler)
    run = _Run(config, model, opt, sched, samples, ScanSpaces(model, samples, config.reuse_maps),
               out, progress, monitor, monitor_every)
    while p.epoch < config.epochs and not _finished(config, p):
        _run_epoch(run, p)
        if p.batch == len(_batches(len(samples), config.batch_size, config.seed, p.epoch)):
            p.epoch, p.batch = p.epoch + 1, 0
            if sched.per == "epoch":
                sched.scheduler.step()
        run.save(p)
    save_checkpoint(out / MODEL_FILE, model, preprocess, scene_center,
                    {"train": to_dict(config), "steps": p.step})
    return TrainResult(model.eval(), out / MODEL_FILE, p.losses, p.step)


def _finished(config: TrainConfig, p: _Progress) -> bool:
    return bool(config.max_steps) and p.step >= config.max_steps


def _run_epoch(run: _Run, p: _Progress) -> None:
    """Optimizer steps of the rest of epoch ``p.epoch``, updating ``p`` in place."""
    config = run.config
    batches = _batches(len(run.samples), config.batch_size, config.seed, p.epoch)
    bar = tqdm(batches[p.batch:], desc=f"epoch {p.epoch + 1}/{config.epochs}", unit="batch",
               disable=not run.progress)
    for idx in bar:
        t0 = time.perf_counter()
        loss = _step(run.model, [run.samples[i] for i in idx], config.loss,
                     [run.spaces[i] for i in idx])
        run.opt.zero_grad(set_to_none=True)
        loss.backward()
        run.opt.step()
        if run.sched.per == "step":
            run.sched.scheduler.step()
        p.batch, p.step = p.batch + 1, p.step + 1
        p.losses.append(float(loss.detach()))
        run.seconds += time.perf_counter() - t0
        bar.set_postfix(loss=f"{p.losses[-1]:.3f}")
        if config.checkpoint_every and p.step % config.checkpoint_every == 0:
            run.save(p)
        if run.monitor is not None and run.monitor_every and p.step % run.monitor_every == 0:
            run.monitor(p.step, run.seconds, run.model)
        if _finished(config, p):
            break

"""The training loop (paper sec. 4.1 settings as defaults: Adam, lr 1e-3, StepLR gamma 0.9 per
epoch, batch 25, 50 epochs, seed 20).

The loop takes a config dataclass and prepared samples (a list in memory, or the streamed
cache :class:`leader.data.stream.CachedSamples`), never CLI options. Its state is saved
atomically after every epoch (and every ``checkpoint_every`` steps), with ``model.pt``, so an
interrupted run resumes where it stopped; a resume with another configuration is refused
(:mod:`leader.train.resume`). A non-finite loss or gradient stops the run before the optimizer
steps (:mod:`leader.train.guard`). Under ``torchrun`` every process trains its share of each
global batch (DistributedDataParallel, BatchNorm statistics over all processes) and process 0
writes the files; one process and N give the same steps (tests/test_distributed.py).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from leader.checkpoint import save_checkpoint
from leader.config import ProjectionConfig, to_dict
from leader.data.batch import ScanBatch
from leader.data.learning import TrainingSample
from leader.data.stream import CachedSamples, FreshSamples, LoaderConfig
from leader.errors import ConfigError
from leader.io import atomic_path, atomic_write_text
from leader.loss import get_loss
from leader.model import LeaderNet, NetworkConfig, make_config
from leader.preprocess import PreprocessConfig
from leader.runtime import tune_cpu_allocator
from leader.train.budget import TimeBudget
from leader.train.distributed import DistContext
from leader.train.global_norm import use_global_batchnorm
from leader.train.guard import check_gradients, check_loss
from leader.train.metrics import MetricsLog
from leader.train.precision import check_precision, weight_dtype
from leader.train.resume import check_resume
from leader.train.schedule import SCHEDULES, Schedule, make_schedule
from leader.train.sources import BatchSource, FreshFeed, MemorySource, ScanSpaces, StreamSource
from leader.train.step import batch_loss
from leader.train.validate import validate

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
    precision: str = "fp32"  # | "bf16" (autocast, for CUDA) | "fp64" (leader.train.precision)
    grad_clip: float = 0.0  # scale gradients down to this global L2 norm (0: no clipping)
    weight_decay: float = 0.0  # AdamW's decoupled decay of the kernels and matrices (0: Adam)
    dropout: float = 0.0  # EncoderConfig.dropout of the preset's encoder (0: none, as the paper)

    def __post_init__(self) -> None:
        get_loss(self.loss)
        if self.batch_size < 1 or self.epochs < 1 or not self.lr > 0:
            raise ConfigError("batch_size, epochs must be >= 1 and lr > 0")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"schedule: expected one of {SCHEDULES}, got {self.schedule!r}")
        if self.warmup_steps < 0 or not 0 <= self.final_lr_ratio <= 1:
            raise ConfigError("warmup_steps must be >= 0 and final_lr_ratio in [0, 1]")
        if not self.grad_clip >= 0:
            raise ConfigError(f"grad_clip must be >= 0 (0: off), got {self.grad_clip}")
        if not self.weight_decay >= 0:
            raise ConfigError(f"weight_decay must be >= 0 (0: off), got {self.weight_decay}")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"dropout must be in [0, 1) (0: off), got {self.dropout}")
        check_precision(self.precision)

    def total_steps(self, num_samples: int) -> int:
        """Optimizer steps of the whole run on ``num_samples`` scans."""
        return self.total_steps_of(-(-num_samples // self.batch_size))

    def total_steps_of(self, steps_per_epoch: int) -> int:
        steps = self.epochs * steps_per_epoch
        return min(steps, self.max_steps) if self.max_steps else steps

    def resume_may_change(self) -> set[str]:
        """Fields a resumed run may change: they do not alter the steps already taken or to
        come (the run length only stops the step schedule; cosine is shaped by it)."""
        free = {"device", "checkpoint_every", "reuse_maps"}
        return free | {"epochs", "max_steps"} if self.schedule == "step" else free


# The recipe for the tiny network on 2 CPU cores (the demo and ``leader ablate --quick``),
# measured on nclt-tiny (BENCHMARKS.md, "Learning"): a cosine decay to 0 from lr 3e-3 after a
# short warm-up, batch 4 (BatchNorm needs >= 4 scans), targets scaled by 1/20.
CPU_RECIPE = TrainConfig(preset="tiny", epochs=50, batch_size=4, lr=3e-3, schedule="cosine",
                         warmup_steps=50, seed=20, coordinate_scale=20.0)


@dataclass
class TrainResult:
    model: LeaderNet
    checkpoint: Path
    losses: list[float] = field(default_factory=list)
    steps: int = 0
    planned_steps: int = 0  # what the configuration asked for (more than steps: time budget)


__all__ = ["CPU_RECIPE", "ScanSpaces", "TrainConfig", "TrainResult", "train"]


@dataclass
class _Progress:
    """Where a run stands: epoch, batches done in it, optimizer steps, loss history."""

    epoch: int = 0
    batch: int = 0
    step: int = 0
    losses: list[float] = field(default_factory=list)
    stop_at: int = 0  # the last step a time budget left (0: none)


def _save_state(out: Path, model, opt, sched: Schedule, p: _Progress) -> None:
    state = {"model": model.state_dict(), "optimizer": opt.state_dict(),
             "scheduler": sched.scheduler.state_dict(), "epoch": p.epoch, "batch": p.batch,
             "step": p.step, "losses": p.losses, "stop_at": p.stop_at}
    if sched.timeline is not None:
        state["timeline"] = sched.timeline.state_dict()
    with atomic_path(out / STATE_FILE) as tmp:
        torch.save(state, tmp)


def _restore(out: Path, model, opt, sched: Schedule) -> _Progress:
    path = out / STATE_FILE
    if not path.is_file():
        return _Progress()
    state = torch.load(path, map_location=model.device, weights_only=True)
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    sched.scheduler.load_state_dict(state["scheduler"])
    if sched.timeline is not None and "timeline" in state:
        sched.timeline.load_state_dict(state["timeline"])
    return _Progress(int(state["epoch"]), int(state["batch"]), int(state["step"]),
                     list(state["losses"]), int(state.get("stop_at", 0)))


Monitor = Callable[[int, float, LeaderNet], None]
"""Called every ``monitor_every`` steps with (step, training seconds so far, model)."""

Samples = Sequence[TrainingSample] | CachedSamples


@dataclass
class _Run:
    """Everything one training run's loop touches."""

    config: TrainConfig
    model: LeaderNet
    net: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    opt: torch.optim.Optimizer
    sched: Schedule
    source: BatchSource
    ctx: DistContext
    out: Path
    progress: bool
    log: MetricsLog | None
    monitor: Monitor | None = None
    monitor_every: int = 0
    seconds: float = 0.0  # optimizer-step time, without the monitor's
    planned: int = 0  # optimizer steps the configuration asks for
    budget: TimeBudget | None = None

    def save(self, p: _Progress) -> None:
        if self.ctx.main:
            _save_state(self.out, self.model, self.opt, self.sched, p)


@dataclass(frozen=True)
class TrainExtras:
    """What a run may add to samples and config: validation, loader, resume policy, process."""

    validation: Samples | None = None  # scans evaluated after every epoch
    loader: LoaderConfig = field(default_factory=LoaderConfig)  # for CachedSamples
    force: bool = False  # resume even when the saved configuration differs
    ctx: DistContext | None = None  # None: the initialised process group, if any
    budget: TimeBudget | None = None  # end by this deadline (leader.train.budget)


def network_config(config: TrainConfig, projection: ProjectionConfig) -> NetworkConfig:
    """The network a training run builds: its preset on ``projection``, with its dropout."""
    net = make_config(config.preset, coordinate_scale=config.coordinate_scale,
                      projection=projection)
    return replace(net, encoder=replace(net.encoder, dropout=config.dropout))


def train(config: TrainConfig, samples: Samples, preprocess: PreprocessConfig,
          scene_center: np.ndarray, out_dir: str | os.PathLike[str], progress: bool = True,
          monitor: Monitor | None = None, monitor_every: int = 0,
          extras: TrainExtras = TrainExtras()) -> TrainResult:
    """Train (or resume training) a LeaderNet on prepared samples; returns the final model."""
    ctx = extras.ctx or DistContext.current()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tune_cpu_allocator()
    _check_config_file(out, config, extras.force, ctx)
    torch.manual_seed(config.seed)
    device = ctx.device(config.device)
    model = LeaderNet(network_config(config, preprocess.projection))
    model.to(device, weight_dtype(config.precision)).train()
    opt = make_optimizer(model, config)
    source = _source(samples, model, config, ctx, extras.loader)
    planned = config.total_steps_of(len(source.global_batches(0)))
    sched = make_schedule(config.schedule, opt, gamma=config.lr_gamma, total_steps=planned,
                          warmup_steps=config.warmup_steps, final_ratio=config.final_lr_ratio)
    p = _restore(out, model, opt, sched)
    net = _parallel(model, ctx)
    run = _Run(config, model, net, opt, sched, source, ctx, out, progress,
               MetricsLog(out, p.step) if ctx.main else None, monitor, monitor_every,
               planned=planned, budget=extras.budget)
    try:
        _run_epochs(run, p, extras.validation, preprocess, scene_center)
    finally:
        if run.log is not None:
            run.log.close()
    _save_model(run, preprocess, scene_center, p)
    ctx.barrier()
    return TrainResult(model.eval(), out / MODEL_FILE, p.losses, p.step, planned)


def make_optimizer(model: torch.nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    """Adam (paper sec. 4.1), or AdamW when ``config.weight_decay`` > 0.

    The decay shrinks only the convolution kernels and linear matrices (tensors of two or more
    dimensions): BatchNorm scales and the biases set offsets and scales, not capacity.
    """
    if not config.weight_decay:
        return torch.optim.Adam(model.parameters(), lr=config.lr)
    params = list(model.parameters())
    groups = [{"params": [q for q in params if q.ndim >= 2], "weight_decay": config.weight_decay},
              {"params": [q for q in params if q.ndim < 2], "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=config.lr)


def _check_config_file(out: Path, config: TrainConfig, force: bool, ctx: DistContext) -> None:
    """Refuse a resume with another configuration; then record the one in use."""
    path = out / "train_config.json"
    if (out / STATE_FILE).is_file():
        check_resume(path, to_dict(config), config.resume_may_change(), force,
                     to_dict(TrainConfig()))
    ctx.barrier()  # every process has read the saved file before process 0 replaces it
    if ctx.main:
        atomic_write_text(path, json.dumps(to_dict(config), indent=2))


def _source(samples: Samples, model: LeaderNet, config: TrainConfig, ctx: DistContext,
            loader: LoaderConfig) -> BatchSource:
    if len(samples) < ctx.world:
        raise ConfigError(f"{len(samples)} training scans for {ctx.world} processes")
    if isinstance(samples, CachedSamples):
        return StreamSource(samples, model, loader, config.batch_size, config.seed, ctx.rank,
                            ctx.world)
    fresh = None
    if isinstance(samples, FreshSamples):
        fresh = FreshFeed(samples.fresh, model, samples[0], loader)
        samples = samples.samples
    return MemorySource(samples, model, config.reuse_maps, config.batch_size, config.seed,
                        ctx.rank, ctx.world, fresh)


def _parallel(model: LeaderNet, ctx: DistContext) -> torch.nn.Module:
    """The model itself, or DDP over it with BatchNorm statistics shared by every process."""
    if ctx.world == 1:
        return model
    use_global_batchnorm(model, dist.new_group())
    ids = [model.device.index] if model.device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids, broadcast_buffers=False)


def _run_epochs(run: _Run, p: _Progress, validation: Samples | None,
                preprocess: PreprocessConfig, scene_center: np.ndarray) -> None:
    config = run.config
    while p.epoch < config.epochs and not _finished(config, p):
        _run_epoch(run, p)
        if p.batch == len(run.source.global_batches(p.epoch)):
            if run.budget is not None:
                run.budget.mark(p.step)
            if validation is not None and len(validation):
                metrics = validate(run.model, validation, config.batch_size, config.loss,
                                   run.ctx, config.precision)
                if run.log is not None:
                    run.log.validation(p.step, p.epoch, metrics)
            p.epoch, p.batch = p.epoch + 1, 0
            if run.sched.per == "epoch":
                run.sched.scheduler.step()
            _save_model(run, preprocess, scene_center, p)
        run.save(p)


def _save_model(run: _Run, preprocess: PreprocessConfig, scene_center: np.ndarray,
                p: _Progress) -> None:
    if run.ctx.main:
        save_checkpoint(run.out / MODEL_FILE, run.model, preprocess, scene_center,
                        {"train": to_dict(run.config), "steps": p.step, "epochs": p.epoch})


def _finished(config: TrainConfig, p: _Progress) -> bool:
    return (bool(config.max_steps) and p.step >= config.max_steps) or \
        (bool(p.stop_at) and p.step >= p.stop_at)


def _apply_budget(run: _Run, p: _Progress) -> None:
    """Move the run's end to the last step its time budget leaves, and the cosine's with it.

    Process 0 decides for every process, so that all stop at the same step.
    """
    if run.budget is None:
        return
    last = run.budget.last_step(p.step, run.planned) if run.ctx.main else 0
    last = int(run.ctx.sum([float(last)])[0])
    if last == (p.stop_at or run.planned):
        return
    if not p.stop_at and run.progress and run.ctx.main:
        tqdm.write(f"time budget: training ends at step {last} of {run.planned}")
    p.stop_at = last
    if run.sched.timeline is not None:
        run.sched.timeline.end_at(p.step, last)


def _batch_loss(run: _Run, batch: ScanBatch, global_size: int) -> torch.Tensor:
    """This process's part of the global batch loss (the mean per-scan loss over it).

    With N processes each returns sum(own scans) * N / global size: DDP averages the
    gradients over the processes, which then equal those of the mean over the global batch.
    """
    per_scan = batch_loss(run.model, batch, run.config.loss, run.config.precision,
                          run.net).per_scan_b
    if run.ctx.world == 1:
        return per_scan.mean()
    return per_scan.sum() * (run.ctx.world / global_size)


def _global_loss(run: _Run, loss: torch.Tensor) -> float:
    """The global batch loss: the mean over the processes of their parts."""
    value = float(loss.detach())
    return value if run.ctx.world == 1 else run.ctx.sum([value])[0] / run.ctx.world


def _run_epoch(run: _Run, p: _Progress) -> None:
    """Optimizer steps of the rest of epoch ``p.epoch``, updating ``p`` in place."""
    config = run.config
    batches = run.source.global_batches(p.epoch)
    bar = tqdm(total=len(batches), initial=p.batch, desc=f"epoch {p.epoch + 1}/{config.epochs}",
               unit="batch", disable=not (run.progress and run.ctx.main))
    with bar:
        for global_idx, batch in zip(batches[p.batch:], run.source.batches(p.epoch, p.batch),
                                     strict=True):
            t0 = time.perf_counter()
            names = [run.source.name(i) for i in global_idx]
            loss = _batch_loss(run, batch, len(global_idx))
            value = _global_loss(run, loss)
            check_loss(value, p.step + 1, p.epoch, names)
            run.opt.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = check_gradients(run.model.parameters(), p.step + 1, p.epoch, names,
                                        config.grad_clip)
            lr = run.opt.param_groups[0]["lr"]
            run.opt.step()
            if run.sched.per == "step":
                run.sched.scheduler.step()
            p.batch, p.step = p.batch + 1, p.step + 1
            p.losses.append(value)
            seconds = time.perf_counter() - t0
            run.seconds += seconds
            _apply_budget(run, p)
            _after_step(run, p, lr, seconds, grad_norm)
            bar.update(1)
            bar.set_postfix(loss=f"{value:.3f}")
            if _finished(config, p):
                break


def _after_step(run: _Run, p: _Progress, lr: float, seconds: float, grad_norm: float) -> None:
    """Log the step, save when due, call the monitor when due."""
    if run.log is not None:
        run.log.step(p.step, p.epoch, p.losses[-1], lr, seconds, grad_norm)
    if run.config.checkpoint_every and p.step % run.config.checkpoint_every == 0:
        run.save(p)
    if run.monitor is not None and run.monitor_every and p.step % run.monitor_every == 0:
        run.monitor(p.step, run.seconds, run.model)

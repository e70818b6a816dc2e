"""Learning diagnostics on a generated dataset: the overfitting ladder, a learning-rate range
test and a profile of the training step.

    python benchmarks/bench_learning.py ladder  --root DIR [--rungs 1,8,0] [--steps 400]
    python benchmarks/bench_learning.py lrrange --root DIR [--steps 200]
    python benchmarks/bench_learning.py profile --root DIR
    python benchmarks/bench_learning.py headfit --root DIR --checkpoint RUN/model.pt [--copies 3]

``DIR`` is a dataset written by ``leader synth`` (e.g. ``--preset nclt-tiny``). Every rung of
the ladder trains the demo recipe (``leader.demo.DemoConfig``, on its voxel grid unless
``--paper-grid``, without the ground unless ``--keep-ground``) on 1, 8 or all (0) training
scans and reports, every ``--every`` steps, the median scene-coordinate error of all encoder
output voxels and of the reliable half (eq. selection) on those scans and on the test run, in
eval mode, against steps and against training seconds (evaluation time excluded).

``headfit`` asks where a trained model's error lives: it freezes the encoder of a checkpoint
(e.g. the demo's), buffers its stride-16 features of the training scans (and of ``--copies``
moved copies of each) once, and refits only the regressor on them for ``--epochs`` epochs
(Adam, cosine from ``--lr``, TRR, batches of 8 scans), printing the scene-coordinate errors
on the training and test scans before and during the refit. A head that closes the gap means
an under-fitted head; one that does not means the encoder's features.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from leader.config import ProjectionConfig
from leader.data.batch import batch_samples
from leader.data.learning import prepare_samples, scene_center
from leader.data.sequence import split_frames
from leader.data.specs import load_spec
from leader.demo import DemoConfig, demo_preprocess
from leader.eval.scene import median_errors, scene_errors
from leader.train.schedule import make_schedule
from leader.train.step import batch_loss
from leader.train.trainer import train


def _step(model, samples: list, loss: str, spaces: list | None = None) -> torch.Tensor:
    """The mean per-scan loss of a batch (spaces built here unless given)."""
    spaces = spaces or [model.scan_space(torch.from_numpy(s.coords_m3)) for s in samples]
    return batch_loss(model, batch_samples(samples, spaces), loss).per_scan_b.mean()


def _data(root: Path, cache: Path, cfg: DemoConfig):
    spec = load_spec("synthetic-nclt")
    pre = demo_preprocess(cfg, spec)
    frames = split_frames(spec, root, "train")
    center = scene_center(np.stack([f.pose_44 for f in frames]), pre.projection.max_range,
                          cfg.center_mode)
    train = prepare_samples(frames, spec, pre, center, 16, cache, progress=False)
    test = prepare_samples(split_frames(spec, root, "test"), spec, pre, center, 16, cache,
                           progress=False)
    return train, test, pre, center


def _subset(samples: list, n: int) -> list:
    return samples if n in (0, len(samples)) else samples[:: max(1, len(samples) // n)][:n]


def ladder(args, cfg: DemoConfig) -> None:
    train_all, test, pre, center = _data(args.root, args.cache, cfg)
    print("| scans | step | seconds | train median m | train reliable m | test median m "
          "| test reliable m |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n in args.rungs:
        samples = _subset(train_all, n)
        # The recipe's schedule spans --steps steps whatever the rung size.
        epochs = math.ceil(args.steps * cfg.train.batch_size / len(samples))
        tcfg = replace(cfg.train, epochs=epochs, max_steps=args.steps)
        monitor = _LadderMonitor(len(samples), samples[:: max(1, len(samples) // 16)],
                                 test[:: max(1, len(test) // 16)])
        with tempfile.TemporaryDirectory() as run:
            train(tcfg, samples, pre, center, run, progress=False, monitor=monitor,
                  monitor_every=args.every)


class _LadderMonitor:
    """Prints one table row: errors on (up to 16 of) the rung's scans and the test scans."""

    def __init__(self, n: int, seen: list, probe: list) -> None:
        self.n, self.seen, self.probe = n, seen, probe

    def __call__(self, step: int, seconds: float, model) -> None:
        tr, te = scene_errors(model, self.seen), scene_errors(model, self.probe)
        print(f"| {self.n} | {step} | {seconds:.0f} | {tr.median_m:.3f} | "
              f"{tr.reliable_median_m:.3f} | {te.median_m:.3f} | {te.reliable_median_m:.3f} |",
              flush=True)


def lr_range(args, cfg: DemoConfig) -> None:
    """Loss against an exponentially increasing learning rate (Smith's range test)."""
    samples, _, pre, _ = _data(args.root, args.cache, cfg)
    from leader.model import LeaderNet, make_config

    torch.manual_seed(cfg.train.seed)
    model = LeaderNet(make_config(cfg.train.preset, coordinate_scale=cfg.train.coordinate_scale,
                                  projection=pre.projection)).train()
    opt = torch.optim.Adam(model.parameters(), lr=args.lr_min)
    rng = np.random.default_rng(0)
    ratio = (args.lr_max / args.lr_min) ** (1 / (args.steps - 1))
    smooth, best = None, math.inf
    print("| step | lr | loss (EMA 0.9) |")
    print("| ---: | ---: | ---: |")
    for step in range(args.steps):
        lr = args.lr_min * ratio**step
        for g in opt.param_groups:
            g["lr"] = lr
        idx = rng.choice(len(samples), cfg.train.batch_size, replace=False)
        loss = _step(model, [samples[i] for i in idx], cfg.train.loss)
        opt.zero_grad()
        loss.backward()
        opt.step()
        value = float(loss.detach())
        smooth = value if smooth is None else 0.9 * smooth + 0.1 * value
        best = min(best, smooth)
        if step % max(1, args.steps // 25) == 0 or step == args.steps - 1:
            print(f"| {step} | {lr:.2e} | {smooth:.3f} |", flush=True)
        if not math.isfinite(smooth) or smooth > 4 * best:
            print(f"diverged at lr {lr:.2e} (step {step})")
            break


def profile(args, cfg: DemoConfig) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    samples, _, pre, center = _data(args.root, args.cache, cfg)
    tcfg = replace(cfg.train, epochs=1, max_steps=3)
    with tempfile.TemporaryDirectory() as run:
        model = train(tcfg, samples[: 3 * tcfg.batch_size], pre, center, run,
                      progress=False).model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    batch = samples[: tcfg.batch_size]
    spaces = [model.scan_space(torch.from_numpy(s.coords_m3)) for s in batch]
    for _ in range(2):  # build the maps, warm up
        _step(model, batch, tcfg.loss, spaces).backward()
    t0 = time.perf_counter()
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        loss = _step(model, batch, tcfg.loss, spaces)
        opt.zero_grad()
        loss.backward()
        opt.step()
    print(f"one step of batch {tcfg.batch_size} (maps reused), profiled: "
          f"{(time.perf_counter() - t0) * 1e3:.0f} ms")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


def head_fit(args, cfg: DemoConfig) -> None:
    """Refit the regressor of ``--checkpoint`` on its frozen encoder's buffered features."""
    import copy

    from leader.checkpoint import load_checkpoint
    from leader.data.augment import AugmentConfig
    from leader.loss import get_loss

    ck = load_checkpoint(args.checkpoint)
    model, spec = ck.build_model(), load_spec("synthetic-nclt")
    augment = AugmentConfig(copies=args.copies, full_yaw=False)
    train_s, test_s = (prepare_samples(split_frames(spec, args.root, split), spec, ck.preprocess,
                                       ck.scene_center, 16, args.cache, progress=False,
                                       augment=aug)
                       for split, aug in (("train", augment), ("test", AugmentConfig())))
    feats = [_encoder_features(model, part) for part in (train_s, test_s)]
    targets = [[torch.from_numpy(s.targets_k3) for s in part] for part in (train_s, test_s)]
    head, scale = copy.deepcopy(model.regressor), model.config.coordinate_scale
    loss_fn = get_loss("trr").fn
    steps = args.epochs * math.ceil(len(train_s) / 8)
    opt = torch.optim.Adam(head.parameters(), lr=args.lr)
    sched = make_schedule("cosine", opt, gamma=1.0, total_steps=steps, warmup_steps=0,
                          final_ratio=0.0).scheduler
    gen = torch.Generator().manual_seed(0)
    print(f"{len(train_s)} training samples, {len(test_s)} test scans")
    print("| epoch | train median m | train reliable m | test median m | test reliable m |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for epoch in range(args.epochs + 1):
        if epoch % max(1, args.epochs // 4) == 0:
            tr, te = (_head_errors(head, f, t, scale) for f, t in zip(feats, targets, strict=True))
            print(f"| {epoch} | {tr.median_m:.3f} | {tr.reliable_median_m:.3f} | "
                  f"{te.median_m:.3f} | {te.reliable_median_m:.3f} |", flush=True)
        order = torch.randperm(len(train_s), generator=gen).tolist()
        for i in range(0, len(order) if epoch < args.epochs else 0, 8):
            idx = order[i:i + 8]
            out_n4 = head(torch.cat([feats[0][j] for j in idx]))
            batch_n = torch.cat([torch.full((feats[0][j].shape[0],), k) for k, j in enumerate(idx)])
            loss = loss_fn(out_n4[:, :3] * scale, torch.cat([targets[0][j] for j in idx]),
                           out_n4[:, 3], batch_n, len(idx)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()


def _encoder_features(model, samples: list) -> list[torch.Tensor]:
    """The frozen (eval-mode) encoder's stride-16 features of each sample, rows as its targets."""
    with torch.inference_mode():
        return [model.encoder(model.make_input([torch.from_numpy(s.coords_m3)],
                                               [torch.from_numpy(s.features_m3)])).feats.clone()
                for s in samples]


def _head_errors(head, feats: list, targets: list, scale: float):
    """Scene-coordinate errors of the head on buffered features (as ``scene_errors``)."""
    from leader.loss import raw_errors

    errors, scores = [], []
    with torch.inference_mode():
        for f_mc, gt_m3 in zip(feats, targets, strict=True):
            out_m4 = head(f_mc)
            errors.append(raw_errors(out_m4[:, :3] * scale, gt_m3).numpy())
            scores.append(out_m4[:, 3].numpy())  # TRR: the reliability score is u itself
    return median_errors(errors, scores)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["ladder", "lrrange", "profile", "headfit"])
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--rungs", default="1,8,0", help="training scans per rung (0: all)")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--lr-min", type=float, default=1e-5)
    ap.add_argument("--lr-max", type=float, default=1e-1)
    ap.add_argument("--checkpoint", type=Path, help="headfit: the trained model")
    ap.add_argument("--copies", type=int, default=0, help="headfit: moved copies per scan")
    ap.add_argument("--epochs", type=int, default=200, help="headfit: epochs of the refit")
    ap.add_argument("--lr", type=float, default=1e-3, help="headfit: peak learning rate")
    ap.add_argument("--paper-grid", action="store_true",
                    help="the paper's 0.2 m / 1,024-bin grid instead of the demo's")
    ap.add_argument("--keep-ground", action="store_true",
                    help="keep the ground points (the paper's input; the demo cuts them)")
    args = ap.parse_args()
    args.rungs = [int(v) for v in args.rungs.split(",")]
    args.cache = args.cache or args.root / ".bench_cache"
    cfg = DemoConfig(projection=ProjectionConfig()) if args.paper_grid else DemoConfig()
    cfg = replace(cfg, ground_clearance=None) if args.keep_ground else cfg
    if args.what == "headfit" and args.checkpoint is None:
        ap.error("headfit needs --checkpoint")
    {"ladder": ladder, "lrrange": lr_range, "profile": profile,
     "headfit": head_fit}[args.what](args, cfg)


if __name__ == "__main__":
    main()

"""Two gloo processes with global batch B train like one process with batch B.

Equal up to the order of float additions: each process's BatchNorm statistics are summed over
both (leader.train.global_norm), the per-process losses are weighted so that DDP's gradient
average is the gradient of the global batch mean, and both processes take their halves of the
same global batches (leader.train.sampler).

What "equal" can mean: Adam's first steps move every weight by about lr * sign(gradient), so
a gradient component near zero whose sign float32 rounding flips (0.1-0.3 % of the weights
here; most biases in front of a BatchNorm, whose gradient is zero in exact arithmetic) moves
by 2 lr the other way, and float32 runs part by ~1e-2 in loss after a few steps. In float64
the rounding is 1e-16 and the same 5 steps agree to 1e-5 in losses and weights; in float32 the
first step's loss agrees to 1e-5 relative (before any weight has moved).
"""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from leader.data.learning import prepare_sample, scene_center
from leader.geometry.se3 import make_pose, rot_z
from leader.preprocess import PreprocessConfig
from leader.train import TrainConfig, train
from leader.train.metrics import read_metrics
from tests import scenes

PRE = PreprocessConfig(rectifier="none")
CONFIG = TrainConfig(preset="tiny", epochs=3, batch_size=4, lr=3e-3, coordinate_scale=10.0,
                     seed=3, max_steps=5, precision="fp64")
FP32 = replace(CONFIG, precision="fp32", max_steps=1)
WORLD = 2


def _samples():
    poses = [make_pose(rot_z(0.4 * k), [6.0 * k, 2.0 * k, 0.0]) for k in range(8)]
    center = scene_center(np.stack(poses), 100.0, "mean")
    return [prepare_sample(scenes.scan(seed=k, columns=300, max_range=30.0), T, PRE, center, 16)
            for k, T in enumerate(poses)], center


def _worker(rank: int, init: str, data: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=WORLD)
    try:
        with open(data, "rb") as handle:
            samples, center = pickle.load(handle)
        for name, config in (("fp64", CONFIG), ("fp32", FP32)):
            result = train(config, samples, PRE, center, f"{out}/{name}", progress=False)
            if rank == 0:
                with open(f"{out}/{name}/result.pkl", "wb") as handle:
                    pickle.dump((result.losses, result.model.state_dict()), handle)
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_gloo_processes_match_one_process(tmp_path):
    samples, center = _samples()
    data = tmp_path / "samples.pkl"
    data.write_bytes(pickle.dumps((samples, center)))
    out = tmp_path / "ddp"
    mp.spawn(_worker, args=(f"file://{tmp_path / 'rendezvous'}", str(data), str(out)),
             nprocs=WORLD, join=True)
    ddp_losses, ddp_state = pickle.loads((out / "fp64" / "result.pkl").read_bytes())
    single = train(CONFIG, samples, PRE, center, tmp_path / "one", progress=False)
    assert len(ddp_losses) == len(single.losses) == 5
    np.testing.assert_allclose(ddp_losses, single.losses, rtol=0, atol=1e-5)
    for name, value in single.model.state_dict().items():
        torch.testing.assert_close(ddp_state[name], value, rtol=0, atol=1e-5, msg=name)
    # Only process 0 writes the run folder; its metrics hold the global losses.
    steps = [r for r in read_metrics(out / "fp64" / "metrics.csv") if r["kind"] == "step"]
    np.testing.assert_allclose([float(r["loss"]) for r in steps], ddp_losses, rtol=1e-5)
    fp32_losses, _ = pickle.loads((out / "fp32" / "result.pkl").read_bytes())
    fp32 = train(FP32, samples, PRE, center, tmp_path / "one32", progress=False)
    np.testing.assert_allclose(fp32_losses, fp32.losses, rtol=1e-5)

"""Process groups for multi-process training (``torchrun``): rank, world size, device.

The library never reads options; :func:`distributed_session` reads only the variables
``torchrun`` sets (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``) and opens gloo on CPU, nccl on
CUDA. Without them (or with a world of one) training stays a plain single process.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.distributed as dist

from leader.errors import ConfigError


@dataclass(frozen=True)
class DistContext:
    """This process's place in the job."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @classmethod
    def current(cls) -> DistContext:
        """The context of the initialised default process group (one process when none)."""
        if not (dist.is_available() and dist.is_initialized()):
            return cls()
        local = int(os.environ.get("LOCAL_RANK", dist.get_rank()))
        return cls(dist.get_rank(), dist.get_world_size(), local)

    def device(self, device: str) -> torch.device:
        """``cuda`` becomes this process's own card ``cuda:LOCAL_RANK``."""
        if device == "cuda" and self.world > 1:
            return torch.device("cuda", self.local_rank)
        return torch.device(device)

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def sum(self, values: list[float]) -> list[float]:
        """Sums of ``values`` over every process (float64, on the CPU or this card)."""
        if self.world == 1:
            return list(values)
        t = torch.tensor(values, dtype=torch.float64, device=_collective_device())
        dist.all_reduce(t)
        return t.tolist()


def _collective_device() -> torch.device:
    if dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")


def backend_for(device: str) -> str:
    """gloo on CPU, nccl on CUDA."""
    return "nccl" if device.startswith("cuda") else "gloo"


@contextlib.contextmanager
def distributed_session(device: str) -> Iterator[DistContext]:
    """Join the ``torchrun`` job described by the environment for the block, if any."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1 or dist.is_initialized():
        yield DistContext.current()
        return
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError("device: 'cuda' was asked for but torch sees no CUDA device")
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend_for(device))
    try:
        yield DistContext.current()
    finally:
        dist.destroy_process_group()

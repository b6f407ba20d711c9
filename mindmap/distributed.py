"""Multi-process training: the torchrun environment, the process group, and launching torchrun from a sweep.

`torchrun --nproc_per_node N -m mindmap.train ...` sets RANK, WORLD_SIZE and LOCAL_RANK; each rank trains on its
share of every global batch under DistributedDataParallel (gloo on CPU, nccl on CUDA) and rank 0 alone writes.
"""
from __future__ import annotations

import datetime
import os
import subprocess
import sys
from dataclasses import dataclass

import torch
import torch.distributed as dist

# a rank that waits on rank 0 (a validation pass, a checkpoint write) must not time out the group
GROUP_TIMEOUT = datetime.timedelta(hours=2)


@dataclass(frozen=True)
class World:
    """This process in a torchrun job: its global rank, the number of processes, its rank on this node."""
    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def current_world() -> World:
    """This process's place in a torchrun job (rank 0 of 1 outside one)."""
    env = os.environ
    return World(int(env.get("RANK", 0)), int(env.get("WORLD_SIZE", 1)), int(env.get("LOCAL_RANK", 0)))


def init_group(world: World, device: torch.device) -> None:
    """Join the job's process group (once per process); nothing to do for one process."""
    if world.size > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", timeout=GROUP_TIMEOUT)


def mean_over_ranks(values: dict[str, torch.Tensor], world: World) -> dict[str, torch.Tensor]:
    """Each loss averaged over the ranks (what one process would have logged for the global batch)."""
    if world.size == 1:
        return values
    names = sorted(values)
    stacked = torch.stack([values[n].detach().float() for n in names])
    dist.all_reduce(stacked)
    return dict(zip(names, stacked / world.size))


def run_torchrun(nproc: int, module: str, args: list[str]) -> None:
    """`python -m torch.distributed.run --standalone --nproc_per_node nproc -m module args` on this node; a failed
    rank raises RuntimeError with the exit code (its output went to this process's stderr)."""
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}",
               "-m", module, *args]
    env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    result = subprocess.run(command, env=env)
    if result.returncode != 0:
        raise RuntimeError(f"torchrun with {nproc} processes failed (exit code {result.returncode}): "
                           f"{' '.join(command[3:])}")

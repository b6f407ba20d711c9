"""The compute device of a run (runtime.device) and its precision: resolved by each stage that computes, named in
every record.

Host-device copies happen at stage boundaries only: a training batch once per step, a decision's tokens once per
decision, a VFM chunk once per call. The TSDF is open3d's CPU volume on every device.
"""
from __future__ import annotations

import contextlib

import torch

from mindmap.config import RuntimeConfig
from mindmap.errors import ConfigError

CPU = torch.device("cpu")  # the default of every function that takes a device


def resolve_device(spec: str) -> torch.device:
    """runtime.device -> a torch.device: auto is cuda when CUDA is available, else cpu; cuda:N must exist."""
    if spec == "auto":
        return torch.device("cuda") if torch.cuda.is_available() else CPU
    if spec == "cpu":
        return CPU
    if not torch.cuda.is_available():
        raise ConfigError(f"runtime.device={spec}: this torch has no CUDA device ({torch.__version__}); "
                          "use cpu or auto, or install a CUDA torch (docs/install.md)")
    device = torch.device(spec)
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"runtime.device={spec}: only {torch.cuda.device_count()} CUDA device(s) here")
    return device


def device_name(device: torch.device) -> str:
    """What a record says of the device: "cpu", or "cuda:N (card name)"."""
    if device.type != "cuda":
        return device.type
    index = device.index if device.index is not None else torch.cuda.current_device()
    return f"cuda:{index} ({torch.cuda.get_device_name(index)})"


def prepare(runtime: RuntimeConfig, local_rank: int = 0, processes: int = 1) -> torch.device:
    """The device this process computes on; of `processes` torchrun ranks on a node, each takes CUDA device
    local_rank (NCCL needs one GPU per rank). TF32 matmuls are allowed on CUDA (CPU numerics are untouched)."""
    device = resolve_device(runtime.device)
    if device.type == "cuda":
        if processes > 1 and (device.index is not None or processes > torch.cuda.device_count()):
            raise ConfigError(f"runtime.device={runtime.device} with {processes} training processes: use cuda and at "
                              f"most one process per GPU ({torch.cuda.device_count()} here)")
        if device.index is None:
            device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    return device


def autocast(device: torch.device, precision: str):
    """bf16 autocast on `device` when precision is bf16, else nothing."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def to_device(batch: dict, device: torch.device) -> dict:
    """A batch of tensors on `device` (a no-op on the CPU)."""
    return {key: value.to(device, non_blocking=True) for key, value in batch.items()}

"""Training-time scene augmentation that works on cached samples (features are not recomputed).

`shift_scene` translates every point of a sample, scene tokens, gripper history and target keypose alike, by one
offset per sample (world metres). The policy's attention sees positions only through differences (rotary 3D
encoding, mindmap/policy/attention.py), so a shift changes only what the absolute inputs say (the history and
noisy-action encoders, the workspace crop): the augmentation asks the policy to place its keypose relative to the
points it observes rather than at remembered absolute places. It plays the part of 3D Diffuser Actor's random
rescale of the camera images, which our cached per-patch features cannot undergo.
"""
from __future__ import annotations

import torch

POINT_KEYS = ("rgbd_xyz", "mesh_xyz", "ext_xyz", "history_pos", "target_pos")  # mindmap/data/sample.py


def draw_shifts(batch_size: int, max_shift: float, generator: torch.Generator) -> torch.Tensor:
    """(B, 3) offsets, each axis uniform in [-max_shift, max_shift] metres, on the CPU."""
    return (2 * torch.rand((batch_size, 3), generator=generator) - 1) * max_shift


def shift_scene(batch: dict, shifts: torch.Tensor) -> dict:
    """The batch with every point key moved by its row's offset (shifts (B, 3) metres); other keys unchanged."""
    out = dict(batch)
    for key in POINT_KEYS:
        if key in batch:
            x = batch[key]
            out[key] = x + shifts.to(x.device, x.dtype).reshape(x.shape[0], *([1] * (x.dim() - 2)), 3)
    return out

"""Synthetic samples in the mindmap/data/sample.py schema, for tests and benchmarks.

Each sample hides a "target object" per end effector: a reconstruction (and RGB-D) token with a
distinctive feature; the next keypose sits at that token's position, with a yaw, closedness and
head yaw that follow from it, so a policy has to read the context (and can generalise to new samples).
"""
from __future__ import annotations

import torch

from mindmap.policy.geometry import quat_to_rot6d


def synthetic_sample(index: int, feature_dim: int, num_eef: int = 1, has_head: bool = False,
                     num_rgbd: int = 81, num_mesh: int = 512, num_ext: int = 0, history: int = 3,
                     workspace=(-0.45, -0.45, 0.78, 0.45, 0.45, 1.30), seed: int = 0) -> dict:
    """One sample (no batch dimension); deterministic in (seed, index). Points in world metres."""
    g = torch.Generator().manual_seed(seed * 1_000_003 + index)
    low, high = torch.tensor(workspace[:3]), torch.tensor(workspace[3:])
    inner_low, inner_high = low + 0.2 * (high - low), high - 0.2 * (high - low)

    def points(n):
        return low + torch.rand(n, 3, generator=g) * (high - low)

    target_pos = inner_low + torch.rand(num_eef, 3, generator=g) * (inner_high - inner_low)
    marker = torch.zeros(feature_dim)
    marker[0] = 3.0
    sample = {}
    for prefix, n in (("rgbd", num_rgbd), ("mesh", num_mesh), ("ext", num_ext)):
        if n == 0 and prefix == "ext":
            continue
        xyz, feat = points(n), 0.3 * torch.randn(n, feature_dim, generator=g)
        for e in range(min(num_eef, n)):  # the target object(s): marked tokens at the target positions
            xyz[e], feat[e] = target_pos[e], marker + 0.5 * e
        mask = torch.ones(n, dtype=torch.bool)
        mask[-max(n // 8, 0):] = False  # some padding, as the dataset builder produces
        mask[:num_eef] = True
        sample.update({f"{prefix}_xyz": xyz, f"{prefix}_feat": feat, f"{prefix}_mask": mask})
    # learnable from the scene: gripper yaw points at the target from the box centre, the gripper
    # closes on targets in the +x half, and the head looks towards the first target
    centre = (low + high) / 2
    angle = torch.atan2(target_pos[:, 1] - centre[1], target_pos[:, 0] - centre[0])
    half = angle / 2
    quat = torch.stack([half.cos(), torch.zeros_like(half), torch.zeros_like(half), half.sin()], -1)
    closed = (target_pos[:, 0] > centre[0]).float()
    yaw = angle[0] / 2
    hist_pos = points(history * num_eef).reshape(history, num_eef, 3)
    hist_quat = torch.randn(history, num_eef, 4, generator=g)
    sample.update(
        history_pos=hist_pos, history_rot6d=quat_to_rot6d(hist_quat),
        history_closedness=(torch.rand(history, num_eef, generator=g) > 0.5).float(),
        history_head_yaw=torch.zeros(history) if not has_head else torch.rand(history, generator=g) - 0.5,
        target_pos=target_pos, target_rot6d=quat_to_rot6d(quat),
        target_closedness=closed,
        target_head_yaw=yaw if has_head else torch.zeros(()))
    return sample


class SyntheticDataset(torch.utils.data.Dataset):
    """`length` synthetic samples; keyword arguments go to `synthetic_sample`."""

    def __init__(self, length: int, feature_dim: int, **kwargs):
        self.length, self.feature_dim, self.kwargs = length, feature_dim, kwargs

    def __len__(self):
        return self.length

    def __getitem__(self, index):
        if not 0 <= index < self.length:
            raise IndexError(index)  # also ends plain iteration over the dataset
        return synthetic_sample(index, self.feature_dim, **self.kwargs)

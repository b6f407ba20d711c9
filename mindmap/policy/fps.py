"""Farthest point sampling in torch, batched, over any feature space, respecting validity masks."""
from __future__ import annotations

import torch

PAIRWISE_LIMIT = 1 << 25  # B * N * N up to this: one pairwise distance matrix (<= 128 MB float32)


@torch.no_grad()
def farthest_point_sample(points: torch.Tensor, mask: torch.Tensor, num_samples: int):
    """Pick `num_samples` indices per batch element, each the valid point farthest from those picked.

    points (B, N, D) in any space (3D Diffuser Actor samples in feature space); mask (B, N) bool.
    Starts from the first valid point, so the result is deterministic. Returns indices (B, M)
    int64 and their validity (B, M) bool: when a row has fewer than M valid points the rest of
    its slots repeat index 0 and are marked invalid.
    """
    B, N, _ = points.shape
    indices = torch.zeros(B, num_samples, dtype=torch.long, device=points.device)
    if num_samples == 0:
        return indices, torch.zeros(B, 0, dtype=torch.bool, device=points.device)
    points = points.float()
    pairwise = None
    if B * N * N <= PAIRWISE_LIMIT:  # one matrix product instead of num_samples passes over (B, N, D)
        sq_norm = (points ** 2).sum(-1)
        pairwise = sq_norm[:, :, None] - 2 * points @ points.transpose(1, 2) + sq_norm[:, None, :]
    distance = torch.full((B, N), float("inf"), device=points.device)
    distance = distance.masked_fill(~mask, -1.0)  # invalid points are never the farthest
    current = mask.float().argmax(1)  # first valid point (0 if none)
    batch = torch.arange(B, device=points.device)
    for i in range(num_samples):
        indices[:, i] = current
        if pairwise is not None:
            new = pairwise[batch, current]
        else:
            new = ((points - points[batch, current][:, None]) ** 2).sum(-1)
        distance = torch.where(mask, torch.minimum(distance, new), distance)
        distance[batch, current] = -0.5  # picked: below every unpicked valid point
        current = distance.argmax(1)
    valid = torch.arange(num_samples, device=points.device)[None] < mask.sum(1, keepdim=True)
    return torch.where(valid, indices, torch.zeros_like(indices)), valid

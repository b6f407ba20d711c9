"""An exponential moving average of a policy's weights, the copy a diffusion policy is evaluated with.

Diffusion Policy (Chi et al. 2023) found evaluating the averaged weights essential. The decay warms up as in
timm and diffusers (min(decay, (1 + t) / (10 + t)) at update t), so early averages do not drag the random init.
"""
from __future__ import annotations

import copy

import torch


class WeightAverage:
    """`average` is a frozen copy of `policy` whose parameters follow it: a <- d a + (1 - d) p after each step;
    buffers are copied as they are."""

    def __init__(self, policy: torch.nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay={decay}: expected a number in (0, 1)")
        self.decay, self.updates = decay, 0
        self.average = copy.deepcopy(policy).eval().requires_grad_(False)

    def current_decay(self) -> float:
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, policy: torch.nn.Module) -> None:
        weight = 1.0 - self.current_decay()
        for average, live in zip(self.average.parameters(), policy.parameters()):
            average.lerp_(live.detach(), weight)
        for average, live in zip(self.average.buffers(), policy.buffers()):
            average.copy_(live)
        self.updates += 1

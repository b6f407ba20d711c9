"""DDPM noise schedules, the DDPM ancestral step and a DDIM (eta = 0) step, epsilon prediction.

Formulas follow Ho et al. 2020 (linear), Rombach et al. / diffusers "scaled_linear" (linear in
sqrt(beta)) and Nichol & Dhariwal 2021 (cosine, "squaredcos_cap_v2", betas capped at 0.999).
Predicted clean samples are clipped to [-1, 1]: positions are normalised to the workspace box
and 6D rotations are unit-vector entries, so both live there.
"""
from __future__ import annotations

import math

import torch

BETA_START, BETA_END = 1e-4, 0.02  # the diffusers defaults 3D Diffuser Actor trains with


def make_betas(name: str, steps: int) -> torch.Tensor:
    """(steps,) float64 betas of schedule `name`."""
    if name == "linear":
        return torch.linspace(BETA_START, BETA_END, steps, dtype=torch.float64)
    if name == "scaled_linear":
        return torch.linspace(BETA_START ** 0.5, BETA_END ** 0.5, steps, dtype=torch.float64) ** 2
    if name == "squaredcos_cap_v2":
        def alpha_bar(t):
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
        return torch.tensor([min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), 0.999)
                             for i in range(steps)], dtype=torch.float64)
    raise ValueError(f"unknown beta schedule {name!r}")


def randn(shape: tuple, generator=None, dtype=torch.float32) -> torch.Tensor:
    """Standard normal draws on the CPU from one generator, or from a list of them, one per row of `shape`
    (row i is then exactly what generator i draws for shape[1:], whatever the batch around it)."""
    if isinstance(generator, (list, tuple)):
        return torch.stack([torch.randn(shape[1:], generator=g, dtype=dtype) for g in generator])
    return torch.randn(shape, generator=generator, dtype=dtype)


def inference_timesteps(train_steps: int, inference_steps: int) -> list[int]:
    """Descending timesteps, evenly spaced from 0 ("leading" spacing): 100/10 -> 90, 80, ..., 0."""
    ratio = train_steps // inference_steps
    return [i * ratio for i in reversed(range(inference_steps))]


class NoiseSchedule:
    """One DDPM schedule: forward noising and reverse steps. Tables are float32 on CPU; inputs may be
    on any device (random draws use a CPU generator, so results do not depend on the device)."""

    def __init__(self, name: str, train_steps: int):
        self.name, self.train_steps = name, train_steps
        betas = make_betas(name, train_steps)
        self.betas = betas.float()
        self.alphas_cumprod = torch.cumprod(1 - betas, 0).float()

    def _abar(self, t: torch.Tensor | int) -> torch.Tensor:
        """alpha_bar at t; t = -1 means 'before the first step' (alpha_bar = 1)."""
        t = torch.as_tensor(t).cpu()
        return torch.where(t >= 0, self.alphas_cumprod[t.clamp_min(0)], torch.ones(()))

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise; x0 (B, ...), t (B,) int64."""
        abar = self._abar(t).to(x0).reshape((-1,) + (1,) * (x0.dim() - 1))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def predict_x0(self, x_t, eps, t: int) -> torch.Tensor:
        abar = self._abar(t)
        return ((x_t - (1 - abar).sqrt() * eps) / abar.sqrt()).clamp(-1, 1)

    def ddpm_step(self, x_t, eps, t: int, t_prev: int, generator=None) -> torch.Tensor:
        """Ancestral step t -> t_prev (t_prev < t; -1 ends), posterior variance 'fixed_small'."""
        abar_t, abar_prev = self._abar(t), self._abar(t_prev)
        beta = 1 - abar_t / abar_prev  # the effective beta when steps are skipped
        x0 = self.predict_x0(x_t, eps, t)
        mean = (abar_prev.sqrt() * beta / (1 - abar_t)) * x0 \
            + ((1 - beta).sqrt() * (1 - abar_prev) / (1 - abar_t)) * x_t
        if t_prev < 0:
            return mean
        variance = ((1 - abar_prev) / (1 - abar_t) * beta).clamp_min(1e-20)
        noise = randn(x_t.shape, generator, x_t.dtype).to(x_t.device)
        return mean + variance.sqrt() * noise

    def ddim_step(self, x_t, eps, t: int, t_prev: int) -> torch.Tensor:
        """Deterministic DDIM step (eta = 0) t -> t_prev."""
        abar_t, abar_prev = self._abar(t), self._abar(t_prev)
        x0 = self.predict_x0(x_t, eps, t)
        eps = (x_t - abar_t.sqrt() * x0) / (1 - abar_t).sqrt()  # consistent with the clipped x0
        return abar_prev.sqrt() * x0 + (1 - abar_prev).sqrt() * eps

"""The denoising transformer (3D Diffuser Actor extended with reconstruction tokens) and `Policy`.

Frames and units: every point (token xyz, history and target positions) is world metres on input
and is normalised to [-1, 1] by the task's workspace box inside the policy; diffusion runs in the
normalised space and `Policy.sample` maps positions back to metres. Rotations are 6D (first two
columns of the world-frame rotation matrix); quaternions are w-x-y-z. Batch keys follow
mindmap/data/sample.py with a leading batch dimension B.

Data flow (one forward):
  context  = [Linear_rgbd(rgbd_feat) ; Linear_mesh(mesh_feat) ; Linear_ext(ext_feat)]   (B, N, D)
  history  = K x E gripper tokens, cross-attending the context                          (B, K*E, D)
  cond     = timestep embedding + MLP(flattened history)                                (B, D)
  sampled  = farthest point sample of the context in feature space (fps_ratio of N)
  actions  = Linear(noisy pos, noisy 6D) + per-effector embedding                       (B, E, D)
             -> cross-attention to the whole context (adaptive LayerNorm on cond)
             -> self-attention over [actions ; sampled]
             -> position branch -> position noise (3) and closedness logit
             -> rotation branch -> rotation noise (6); head yaw from all effectors' position features
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from mindmap.config import DiffusionConfig, ModelConfig
from mindmap.data.sample import TOKEN_STREAMS
from mindmap.policy.attention import AttentionLayer
from mindmap.policy.fps import farthest_point_sample
from mindmap.policy.geometry import matrix_to_quat, matrix_to_rot6d, rot6d_to_matrix
from mindmap.policy.schedules import NoiseSchedule, inference_timesteps, randn

POSITION_WEIGHT, ROTATION_WEIGHT = 30.0, 10.0  # loss weights of 3D Diffuser Actor / mindmap


def token_streams(cfg: ModelConfig) -> list[str]:
    """Batch key prefixes of the context streams this model reads ("rgbd", "mesh", "ext")."""
    streams = {"rgbd": ["rgbd"], "mesh": ["mesh"], "rgbd_and_mesh": ["rgbd", "mesh"]}[cfg.inputs]
    return [TOKEN_STREAMS[s] for s in streams] + ([TOKEN_STREAMS["external"]] if cfg.external_camera else [])


def mlp(dim_in: int, dim_hidden: int, dim_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim_in, dim_hidden), nn.ReLU(), nn.Linear(dim_hidden, dim_out))


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of integer timesteps t (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / max(half, 1))
    angles = t.float()[:, None] * freqs[None]
    return F.pad(torch.cat([angles.sin(), angles.cos()], dim=-1), (0, dim - 2 * half))


class Branch(nn.Module):
    """Position or rotation branch: projection, conditioned self-attention layers, 2-layer predictor."""

    def __init__(self, dim: int, num_heads: int, num_layers: int, out_dim: int):
        super().__init__()
        self.proj = nn.Linear(dim, dim)
        self.layers = nn.ModuleList(AttentionLayer(dim, num_heads, conditioned=True) for _ in range(num_layers))
        self.predictor = mlp(dim, dim, out_dim)

    def forward(self, tokens, pos, mask, cond, num_actions: int):
        """tokens (B, E + M, D) = [actions ; sampled context] -> (prediction (B, E, out), features (B, E, D))."""
        x = self.proj(tokens)
        for layer in self.layers:
            x = layer(x, pos, None, None, mask, cond, self_attention=True)
        features = x[:, :num_actions]
        return self.predictor(features), features


class DenoisingTransformer(nn.Module):
    """Predicts position and rotation noise, closedness logits and head yaw from tokens.

    Inputs are already workspace-normalised (see `Policy`). feature_dim C is the per-token
    feature size; num_eef E; has_head adds the head-yaw input and output (humanoid tasks)."""

    def __init__(self, cfg: ModelConfig, feature_dim: int, num_eef: int, has_head: bool):
        super().__init__()
        D, H = cfg.embedding_dim, cfg.num_heads
        self.cfg, self.num_eef, self.has_head = cfg, num_eef, has_head
        self.streams = token_streams(cfg)
        self.encoders = nn.ModuleDict({s: nn.Linear(feature_dim, D) for s in self.streams})  # separate per stream
        # history token input: normalised position 3 + 6D rotation 6 + closedness 1 (+ head yaw cos, sin)
        self.history_encoder = nn.Linear(10 + 2 * has_head, D)
        self.history_embedding = nn.Parameter(0.02 * torch.randn(cfg.history, num_eef, D))
        self.history_layers = nn.ModuleList(AttentionLayer(D, H) for _ in range(cfg.num_history_layers))
        self.history_summary = mlp(cfg.history * num_eef * D, D, D)
        self.time_embedding = nn.Sequential(nn.Linear(D, D), nn.SiLU(), nn.Linear(D, D))
        self.action_encoder = nn.Linear(9, D)
        self.action_embedding = nn.Parameter(0.02 * torch.randn(num_eef, D))
        self.cross_layers = nn.ModuleList(AttentionLayer(D, H, conditioned=True) for _ in range(cfg.num_cross_layers))
        self.self_layers = nn.ModuleList(AttentionLayer(D, H, conditioned=True) for _ in range(cfg.num_self_layers))
        self.position_branch = Branch(D, H, cfg.num_branch_layers, 3)
        self.rotation_branch = Branch(D, H, cfg.num_branch_layers, 6)
        self.closedness_head = mlp(D, D, 1)
        self.head_yaw_head = mlp(num_eef * D, D, 1) if has_head else None

    def encode(self, context: dict, history: dict) -> dict:
        """Everything that does not depend on the noisy action; computed once per sampling call.

        context: {stream: (xyz (B,N,3) normalised, feat (B,N,C), mask (B,N) bool)};
        history: pos (B,K,E,3) normalised, rot6d (B,K,E,6), closedness (B,K,E), head_yaw (B,K)."""
        feats = torch.cat([self.encoders[s](context[s][1]) for s in self.streams], dim=1)
        pos = torch.cat([context[s][0] for s in self.streams], dim=1)
        mask = torch.cat([context[s][2] for s in self.streams], dim=1)
        B, K, E = history["pos"].shape[:3]
        parts = [history["pos"], history["rot6d"], history["closedness"][..., None]]
        if self.has_head:
            yaw = history["head_yaw"][:, :, None, None].expand(B, K, E, 1)
            parts += [yaw.cos(), yaw.sin()]
        hist = (self.history_encoder(torch.cat(parts, -1)) + self.history_embedding).flatten(1, 2)
        hist_pos = history["pos"].flatten(1, 2)
        for layer in self.history_layers:
            hist = layer(hist, hist_pos, feats, pos, mask)
        num_samples = max(1, math.ceil(self.cfg.fps_ratio * feats.shape[1]))
        index, sampled_mask = farthest_point_sample(feats.detach(), mask, num_samples)
        gather = lambda x: torch.gather(x, 1, index[..., None].expand(-1, -1, x.shape[-1]))  # noqa: E731
        return dict(feats=feats, pos=pos, mask=mask, history=self.history_summary(hist.flatten(1)),
                    sampled=gather(feats), sampled_pos=gather(pos), sampled_mask=sampled_mask)

    def denoise(self, enc: dict, noisy_pos, noisy_rot6d, t) -> dict:
        """noisy_pos (B,E,3) normalised, noisy_rot6d (B,E,6), t (B,) int64 -> predictions dict."""
        B, E, _ = noisy_pos.shape
        cond = self.time_embedding(timestep_embedding(t, self.cfg.embedding_dim)) + enc["history"]
        x = self.action_encoder(torch.cat([noisy_pos, noisy_rot6d], -1)) + self.action_embedding
        for layer in self.cross_layers:
            x = layer(x, noisy_pos, enc["feats"], enc["pos"], enc["mask"], cond)
        tokens = torch.cat([x, enc["sampled"]], 1)
        pos = torch.cat([noisy_pos, enc["sampled_pos"]], 1)
        mask = torch.cat([torch.ones(B, E, dtype=torch.bool, device=x.device), enc["sampled_mask"]], 1)
        for layer in self.self_layers:
            tokens = layer(tokens, pos, None, None, mask, cond, self_attention=True)
        eps_pos, pos_features = self.position_branch(tokens, pos, mask, cond, E)
        eps_rot, _ = self.rotation_branch(tokens, pos, mask, cond, E)
        out = dict(pos=eps_pos, rot6d=eps_rot, closedness=self.closedness_head(pos_features).squeeze(-1))
        if self.has_head:
            out["head_yaw"] = self.head_yaw_head(pos_features.flatten(1)).squeeze(-1)
        return out


class Policy(nn.Module):
    """The trainable policy: workspace normalisation, the DDPM loss and the sampler around the network.

    workspace = (xmin, ymin, zmin, xmax, ymax, zmax), world metres."""

    def __init__(self, model_cfg: ModelConfig, diffusion_cfg: DiffusionConfig, feature_dim: int,
                 num_eef: int, has_head: bool, workspace):
        super().__init__()
        self.model_cfg, self.diffusion_cfg = model_cfg, diffusion_cfg
        self.feature_dim, self.num_eef, self.has_head = feature_dim, num_eef, has_head
        self.workspace = tuple(float(w) for w in workspace)
        self.register_buffer("ws_low", torch.tensor(self.workspace[:3]), persistent=False)
        self.register_buffer("ws_high", torch.tensor(self.workspace[3:]), persistent=False)
        self.model = DenoisingTransformer(model_cfg, feature_dim, num_eef, has_head)
        self.position_schedule = NoiseSchedule(diffusion_cfg.position_schedule, diffusion_cfg.train_steps)
        self.rotation_schedule = NoiseSchedule(diffusion_cfg.rotation_schedule, diffusion_cfg.train_steps)

    # -------------------------------------------------------------- normalisation
    def normalise(self, xyz: torch.Tensor) -> torch.Tensor:
        """World metres (..., 3) -> workspace box mapped to [-1, 1]^3."""
        return 2 * (xyz - self.ws_low) / (self.ws_high - self.ws_low) - 1

    def denormalise(self, xyz: torch.Tensor) -> torch.Tensor:
        return (xyz + 1) / 2 * (self.ws_high - self.ws_low) + self.ws_low

    def encode(self, batch: dict) -> dict:
        context = {}
        for s in self.model.streams:
            xyz = self.normalise(batch[f"{s}_xyz"].float())
            in_box = (xyz.abs() <= 1).all(-1)
            context[s] = (xyz, batch[f"{s}_feat"].float(), batch[f"{s}_mask"].bool() & in_box)
        K = batch["history_pos"].shape[1]
        if K != self.model_cfg.history:
            raise ValueError(f"batch history has K={K}, model.history={self.model_cfg.history}")
        history = dict(pos=self.normalise(batch["history_pos"].float()), rot6d=batch["history_rot6d"].float(),
                       closedness=batch["history_closedness"].float(),
                       head_yaw=batch["history_head_yaw"].float() if self.has_head else None)
        return self.model.encode(context, history)

    # -------------------------------------------------------------- training
    def draw_training_noise(self, batch_size: int, generator: torch.Generator | None = None) -> dict:
        """Timesteps t (B,), position noise (B,E,3) and rotation noise (B,E,6) of a training batch, on the CPU.
        Drawn for the global batch, so every DDP rank takes its rows of the noise one process would draw."""
        B, E = batch_size, self.num_eef
        t = torch.randint(0, self.diffusion_cfg.train_steps, (B,), generator=generator)
        pos = torch.randn((B, E, 3), generator=generator)
        return dict(t=t, pos=pos, rot=torch.randn((B, E, 6), generator=generator))

    def forward(self, batch: dict, noise: dict) -> dict:
        """The training losses (forward is what DistributedDataParallel wraps)."""
        return self.compute_loss(batch, noise=noise)

    def compute_loss(self, batch: dict, generator: torch.Generator | None = None, noise: dict | None = None) -> dict:
        """Scalar losses: total = 30 L1(pos noise) + 10 L1(rot noise) + BCE(closedness) + MSE(head yaw).
        noise: draw_training_noise's rows for this batch, else drawn here from `generator`."""
        x0_pos = self.normalise(batch["target_pos"].float())
        x0_rot = batch["target_rot6d"].float()
        dev = x0_pos.device
        noise = noise or self.draw_training_noise(x0_pos.shape[0], generator)
        t, noise_pos, noise_rot = noise["t"].to(dev), noise["pos"].to(dev), noise["rot"].to(dev)
        pred = self.model.denoise(self.encode(batch), self.position_schedule.add_noise(x0_pos, noise_pos, t),
                                  self.rotation_schedule.add_noise(x0_rot, noise_rot, t), t)
        losses = dict(pos=F.l1_loss(pred["pos"], noise_pos), rot=F.l1_loss(pred["rot6d"], noise_rot),
                      closedness=F.binary_cross_entropy_with_logits(
                          pred["closedness"], batch["target_closedness"].float()))
        losses["head_yaw"] = (F.mse_loss(pred["head_yaw"], batch["target_head_yaw"].float())
                              if self.has_head else torch.zeros((), device=dev))
        losses["total"] = (POSITION_WEIGHT * losses["pos"] + ROTATION_WEIGHT * losses["rot"]
                           + losses["closedness"] + losses["head_yaw"])
        return losses

    # -------------------------------------------------------------- inference
    @torch.no_grad()
    def sample(self, batch: dict, generator: torch.Generator | list | None = None,
               sampler: str | None = None, steps: int | None = None) -> dict:
        """Denoise the next keypose from pure noise.

        generator: one CPU generator, or one per batch row (a batch of episodes: each row gets the noise it
        would get alone). sampler "ddpm" or "ddim" and steps default to the diffusion config (100-step DDPM in the
        paper). Returns pos (B,E,3) world metres, rot6d (B,E,6) orthonormalised, quat (B,E,4)
        w-x-y-z, closedness (B,E) in [0, 1], head_yaw (B,) radians (zeros without a head)."""
        sampler = sampler or self.diffusion_cfg.sampler
        steps = steps or self.diffusion_cfg.inference_steps
        enc = self.encode(batch)
        B, E = batch["history_pos"].shape[0], self.num_eef
        dev = self.ws_low.device
        x_pos = randn((B, E, 3), generator).to(dev)
        x_rot = randn((B, E, 6), generator).to(dev)
        timesteps = inference_timesteps(self.diffusion_cfg.train_steps, steps)
        for i, t in enumerate(timesteps):
            t_prev = timesteps[i + 1] if i + 1 < len(timesteps) else -1
            pred = self.model.denoise(enc, x_pos, x_rot, torch.full((B,), t, dtype=torch.long, device=dev))
            if sampler == "ddpm":
                x_pos = self.position_schedule.ddpm_step(x_pos, pred["pos"], t, t_prev, generator)
                x_rot = self.rotation_schedule.ddpm_step(x_rot, pred["rot6d"], t, t_prev, generator)
            elif sampler == "ddim":
                x_pos = self.position_schedule.ddim_step(x_pos, pred["pos"], t, t_prev)
                x_rot = self.rotation_schedule.ddim_step(x_rot, pred["rot6d"], t, t_prev)
            else:
                raise ValueError(f"unknown sampler {sampler!r}")
        matrix = rot6d_to_matrix(x_rot)
        head_yaw = pred["head_yaw"] if self.has_head else torch.zeros(B, device=dev)
        return dict(pos=self.denormalise(x_pos), rot6d=matrix_to_rot6d(matrix), quat=matrix_to_quat(matrix),
                    closedness=torch.sigmoid(pred["closedness"]), head_yaw=head_yaw)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def describe_parameters(policy: Policy) -> str:
    """One line: total trainable parameters and the share of each part (printed by the trainer)."""
    parts = ", ".join(f"{name} {parameter_count(child) / 1e3:.0f}k" for name, child in policy.model.named_children())
    return f"policy: {parameter_count(policy) / 1e6:.2f}M trainable parameters ({parts})"

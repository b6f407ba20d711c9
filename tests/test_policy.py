"""Policy building blocks: rotations, rotary attention, masks, FPS, schedules, overfit, variants."""
import math

import pytest
import torch
from fixtures.synthetic_samples import SyntheticDataset
from torch.utils.data import default_collate

from mindmap.config import DiffusionConfig, ModelConfig
from mindmap.policy import geometry as geo
from mindmap.policy.attention import MultiHeadAttention
from mindmap.policy.fps import farthest_point_sample
from mindmap.policy.model import Policy
from mindmap.policy.schedules import NoiseSchedule, inference_timesteps, make_betas

torch.set_num_threads(1)
ARM_WS = (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30)
HUMANOID_WS = (-1.0, -1.0, 0.5, 1.0, 1.0, 1.6)
TINY = ModelConfig(embedding_dim=24, num_heads=2, num_history_layers=1, num_cross_layers=1,
                   num_self_layers=1, num_branch_layers=1)


def random_quats(n, seed=0):
    q = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed))
    return q / q.norm(dim=-1, keepdim=True)


# ---------------------------------------------------------------- geometry

def test_rot6d_round_trip():
    R = geo.quat_to_matrix(random_quats(500))
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3).expand(500, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(500), atol=1e-5)
    d6 = geo.matrix_to_rot6d(R)
    assert torch.equal(d6[:, :3], R[:, :, 0]) and torch.equal(d6[:, 3:], R[:, :, 1])
    assert torch.allclose(geo.rot6d_to_matrix(d6), R, atol=1e-5)
    # Gram-Schmidt turns any perturbed (scaled, skewed) 6D vector back into the nearest-by-columns rotation
    noisy = 2.5 * d6 + 0.05 * torch.randn(d6.shape, generator=torch.Generator().manual_seed(1))
    R2 = geo.rot6d_to_matrix(noisy)
    assert torch.allclose(R2 @ R2.transpose(-1, -2), torch.eye(3).expand(500, 3, 3), atol=1e-5)
    assert geo.rotation_angle_between(R, R2).max() < 0.1


def test_quaternion_conversions():
    assert torch.allclose(geo.quat_to_matrix(torch.tensor([1.0, 0, 0, 0])), torch.eye(3))
    c = math.sqrt(0.5)  # 90 degrees about z maps x to y (w-x-y-z order)
    Rz = geo.quat_to_matrix(torch.tensor([c, 0, 0, c]))
    assert torch.allclose(Rz @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)
    q = random_quats(500)
    q = torch.where(q[:, :1] < 0, -q, q)
    q = torch.cat([q, torch.tensor([[0.0, 1, 0, 0], [0.0, 0, 1, 0], [0.0, 0, 0, 1], [1e-4, 0.6, 0.8, 0]])])
    q = q / q.norm(dim=-1, keepdim=True)
    back = geo.matrix_to_quat(geo.quat_to_matrix(q))
    assert torch.allclose(back.abs(), q.abs(), atol=1e-4)  # equal up to the double cover sign
    assert torch.allclose((back * q).sum(-1).abs(), torch.ones(len(q)), atol=1e-5)
    assert (back[:, 0] >= 0).all()
    assert torch.allclose(geo.rot6d_to_quat(geo.quat_to_rot6d(q)).abs(), q.abs(), atol=1e-4)


# ---------------------------------------------------------------- attention

def _attention_inputs(seed=0, B=2, Nq=5, Nk=7, D=36):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(B, Nq, D, generator=g), torch.randn(B, Nk, D, generator=g),
            torch.rand(B, Nq, 3, generator=g) * 2 - 1, torch.rand(B, Nk, 3, generator=g) * 2 - 1)


@pytest.mark.parametrize("dim,heads", [(36, 2), (120, 8)])  # 120/8 = 15 channels: 12 rotate, 3 pass
def test_rotary_attention_is_shift_invariant(dim, heads):
    torch.manual_seed(0)
    attn = MultiHeadAttention(dim, heads)
    q, k, qp, kp = _attention_inputs(D=dim)
    shift = torch.tensor([0.7, -1.3, 2.1])
    out = attn(q, k, qp, kp)
    assert torch.allclose(attn(q, k, qp + shift, kp + shift), out, atol=1e-4)
    assert not torch.allclose(attn(q, k, qp + shift, kp), out, atol=1e-3)  # positions do matter


def test_masked_tokens_get_no_attention():
    torch.manual_seed(0)
    attn = MultiHeadAttention(36, 2)
    q, k, qp, kp = _attention_inputs()
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[0, 4:] = False
    mask[1] = False  # a fully masked row: output must be zeros, not NaN
    out = attn(q, k, qp, kp, mask)
    k2, kp2 = k.clone(), kp.clone()
    k2[0, 4:] += 100 * torch.randn(3, 36)
    kp2[0, 4:] += 5.0
    out2 = attn(q, k2, qp, kp2, mask)
    assert torch.equal(out[0], out2[0])
    assert torch.equal(out[1], torch.zeros_like(out[1]))
    q.requires_grad_(True)
    attn(q, k, qp, kp, mask).sum().backward()
    assert torch.isfinite(q.grad).all()


def test_fps_respects_mask_and_spreads():
    x = torch.linspace(0, 1, 11)
    points = torch.stack([x, torch.zeros(11), torch.zeros(11)], -1)[None].repeat(2, 1, 1)
    mask = torch.ones(2, 11, dtype=torch.bool)
    mask[1, :3] = False
    mask[1, 10] = False
    idx, valid = farthest_point_sample(points, mask, 3)
    assert sorted(idx[0].tolist()) == [0, 5, 10] and valid.all()
    assert idx[1, 0] == 3 and set(idx[1].tolist()) == {3, 9, 6}
    idx, valid = farthest_point_sample(points, mask, 9)  # row 1 has only 7 valid points
    assert valid[0].all() and valid[1].sum() == 7
    assert len(set(idx[1][valid[1]].tolist())) == 7 and mask[1][idx[1][valid[1]]].all()


# ---------------------------------------------------------------- schedules

def test_schedules_match_formulas():
    T = 100
    lin = make_betas("linear", T)
    assert math.isclose(lin[0], 1e-4) and math.isclose(lin[-1], 0.02) and torch.allclose(lin.diff(), lin.diff()[:1])
    sl = make_betas("scaled_linear", T)
    assert math.isclose(sl[0], 1e-4) and math.isclose(sl[-1], 0.02, rel_tol=1e-9)
    assert torch.allclose(sl.sqrt().diff(), sl.sqrt().diff()[:1])
    cos = make_betas("squaredcos_cap_v2", T)
    f = lambda t: math.cos((t / T + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    abar = torch.cumprod(1 - cos, 0)
    for t in (0, 10, 50, 98):
        assert math.isclose(abar[t], f(t + 1) / f(0), rel_tol=1e-6)
    assert cos.max() <= 0.999
    for name in ("linear", "scaled_linear", "squaredcos_cap_v2"):
        s = NoiseSchedule(name, T)
        assert (s.alphas_cumprod.diff() < 0).all() and 0 < s.alphas_cumprod[-1] < s.alphas_cumprod[0] < 1
    assert inference_timesteps(100, 10) == list(range(90, -1, -10))
    assert inference_timesteps(100, 100) == list(range(99, -1, -1))


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_sampler_with_oracle_noise_recovers_sample(sampler):
    """Given the exact noise, every reverse step lands on the forward process of x0."""
    s = NoiseSchedule("squaredcos_cap_v2", 100)
    x0 = torch.rand(4, 6) * 2 - 1
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4, 6, generator=g)
    steps = inference_timesteps(100, 100 if sampler == "ddpm" else 10)
    for i, t in enumerate(steps):
        abar = s.alphas_cumprod[t]
        eps = (x - abar.sqrt() * x0) / (1 - abar).sqrt()
        t_prev = steps[i + 1] if i + 1 < len(steps) else -1
        x = s.ddpm_step(x, eps, t, t_prev, g) if sampler == "ddpm" else s.ddim_step(x, eps, t, t_prev)
    assert torch.allclose(x, x0, atol=1e-4)


# ---------------------------------------------------------------- whole policy

def _batch(n, feature_dim, num_eef=1, has_head=False, workspace=ARM_WS, **kwargs):
    ds = SyntheticDataset(n, feature_dim, num_eef=num_eef, has_head=has_head, workspace=workspace, **kwargs)
    return default_collate([ds[i] for i in range(n)])


def _overfit_policy(seed: int = 0):
    """A small policy trained to overfit four synthetic samples (four noise draws each); returns it, the
    samples and its loss on one fixed noise draw before and after training."""
    torch.manual_seed(seed)
    batch = _batch(4, 8, num_rgbd=12, num_mesh=24)
    repeated = {k: v.repeat((4,) + (1,) * (v.dim() - 1)) for k, v in batch.items()}
    model_cfg = ModelConfig(embedding_dim=48, num_heads=4, num_history_layers=1, num_cross_layers=1,
                            num_self_layers=1, num_branch_layers=1)
    policy = Policy(model_cfg, DiffusionConfig(sampler="ddim", inference_steps=10), 8, 1, False, ARM_WS)
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3, weight_decay=0)
    gen = torch.Generator().manual_seed(seed)
    first = policy.compute_loss(repeated, torch.Generator().manual_seed(99))["total"].item()
    for _ in range(600):
        loss = policy.compute_loss(repeated, gen)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    last = policy.compute_loss(repeated, torch.Generator().manual_seed(99))["total"].item()
    return policy, batch, first, last


def _sample_draws(policy, batch, sampler, steps, draws=range(1, 6)):
    """Position error (metres), rotation error (radians) and closedness, (draws, B, E), over noise draws."""
    target_rot = geo.rot6d_to_matrix(batch["target_rot6d"])
    pos_err, angle, closedness = [], [], []
    for draw in draws:
        out = policy.sample(batch, torch.Generator().manual_seed(draw), sampler=sampler, steps=steps)
        pos_err.append((out["pos"] - batch["target_pos"]).norm(dim=-1))
        angle.append(geo.rotation_angle_between(geo.rot6d_to_matrix(out["rot6d"]), target_rot))
        closedness.append(out["closedness"])
    return torch.stack(pos_err), torch.stack(angle), torch.stack(closedness)


def test_overfit_then_sample_returns_targets():
    policy, batch, first, last = _overfit_policy()
    assert last < 0.4 * first, (first, last)
    # DDPM, the cpu preset's 25 steps and the paper's 100, on five noise draws. The trained weights follow the CPU's
    # kernels, so the bounds hold over training seeds 0-11 under ATEN_CPU_CAPABILITY avx512, avx2 and default
    # (measured 2026-12-24): the median over draws was at worst 1.8 cm and 18 deg, the mean closedness at least 0.28
    # from 0.5; single draws reached 7.1 cm, 28 deg and a wrong closedness, which one CI run hit (0.42 for a 1).
    # An untrained policy is 60-70 cm and 150 deg off. DDIM-10 from pure noise starts off the training
    # distribution (docs/findings.md), its median error reached 12 cm: it is held to being deterministic and to
    # its mean closedness (at least 0.16 from 0.5).
    for sampler, steps in (("ddpm", 25), ("ddpm", 100)):
        pos_err, angle, closedness = _sample_draws(policy, batch, sampler, steps)
        assert pos_err.median(0).values.max() < 0.03, (sampler, steps, pos_err)  # metres, in a 0.9 m box
        assert pos_err.max() < 0.10, (sampler, steps, pos_err)
        assert angle.median(0).values.max() < math.radians(25), (sampler, steps, angle)
        assert angle.max() < math.radians(45), (sampler, steps, angle)
        assert torch.equal(closedness.mean(0).round(), batch["target_closedness"]), (sampler, steps, closedness)
    ddim = [policy.sample(batch, torch.Generator().manual_seed(1), sampler="ddim", steps=10) for _ in range(2)]
    assert torch.equal(ddim[0]["pos"], ddim[1]["pos"])  # deterministic given its starting noise
    closedness = _sample_draws(policy, batch, "ddim", 10)[2]
    assert torch.equal(closedness.mean(0).round(), batch["target_closedness"]), closedness


VARIANTS = ["mindmap", "recon_only", "no_vfm", "feature_blending", "diffuser_actor", "privileged_camera"]


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("task,num_eef,has_head,ws", [("cube_stacking", 1, False, ARM_WS),
                                                       ("drill_in_box", 2, True, HUMANOID_WS)])
def test_each_variant_builds_and_runs(variant, task, num_eef, has_head, ws):
    from mindmap.variants import build_config
    cfg = build_config(task, variant, preset="smoke")
    C = cfg.features.dim or 3
    torch.manual_seed(0)
    policy = Policy(cfg.model, cfg.diffusion, C, num_eef, has_head, ws)
    batch = _batch(2, C, num_eef, has_head, ws, num_rgbd=16, num_mesh=32, num_ext=16)
    if cfg.model.inputs == "rgbd":  # streams the variant does not read may be absent
        for key in ("mesh_xyz", "mesh_feat", "mesh_mask"):
            batch.pop(key)
    losses = policy.compute_loss(batch)
    assert set(losses) == {"total", "pos", "rot", "closedness", "head_yaw"}
    assert all(torch.isfinite(v) and v.dim() == 0 for v in losses.values())
    assert (losses["head_yaw"] > 0) == has_head
    losses["total"].backward()
    out = policy.sample(batch, torch.Generator().manual_seed(0))
    assert out["pos"].shape == (2, num_eef, 3) and out["rot6d"].shape == (2, num_eef, 6)
    assert out["quat"].shape == (2, num_eef, 4) and out["closedness"].shape == (2, num_eef)
    assert out["head_yaw"].shape == (2,)
    assert ((out["closedness"] >= 0) & (out["closedness"] <= 1)).all()
    assert torch.allclose(out["quat"].norm(dim=-1), torch.ones(2, num_eef), atol=1e-5)
    streams = set(policy.model.streams)
    expected = {"rgbd": {"rgbd"}, "mesh": {"mesh"}, "rgbd_and_mesh": {"rgbd", "mesh"}}[cfg.model.inputs]
    assert streams == expected | ({"ext"} if cfg.model.external_camera else set())


def test_out_of_workspace_tokens_are_masked():
    torch.manual_seed(0)
    policy = Policy(TINY, DiffusionConfig(train_steps=10, inference_steps=2), 8, 1, False, ARM_WS).eval()
    batch = _batch(1, 8, num_rgbd=10, num_mesh=20)
    far = {k: v.clone() for k, v in batch.items()}
    far["mesh_xyz"][0, 5] = torch.tensor([5.0, 5.0, 5.0])  # outside the box: must be ignored
    far["mesh_feat"][0, 5] = 50.0
    ref = policy.compute_loss(batch, torch.Generator().manual_seed(0))["total"]
    batch["mesh_mask"][0, 5] = False
    ref_masked = policy.compute_loss(batch, torch.Generator().manual_seed(0))["total"]
    got = policy.compute_loss(far, torch.Generator().manual_seed(0))["total"]
    assert torch.allclose(got, ref_masked) and not torch.allclose(got, ref)


def test_fps_pairwise_and_streaming_paths_agree(monkeypatch):
    import mindmap.policy.fps as fps
    g = torch.Generator().manual_seed(0)
    points, mask = torch.randn(3, 50, 6, generator=g), torch.rand(3, 50, generator=g) > 0.3
    fast = fps.farthest_point_sample(points, mask, 12)
    monkeypatch.setattr(fps, "PAIRWISE_LIMIT", 0)
    slow = fps.farthest_point_sample(points, mask, 12)
    assert torch.equal(fast[0], slow[0]) and torch.equal(fast[1], slow[1])

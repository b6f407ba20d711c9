"""Benchmark the policy on this machine: training iterations per second (forward + backward +
AdamW step) and per-keypose sampling latency (batch 1), full 100-step DDPM vs the fast sampler,
for the cpu and paper presets, with synthetic tokens of each preset's sizes.

    .venv/bin/python tools/bench_policy.py [--presets cpu paper] [--iters 10] [--threads 2]
    .venv/bin/python tools/bench_policy.py --presets cpu --widths 60 120 180   # token width D, D / 15 heads
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch
from torch.utils.data import default_collate

from mindmap.policy.model import describe_parameters

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' synthetic fixtures
from fixtures.synthetic_samples import SyntheticDataset

from mindmap.data.sample import PolicyShape
from mindmap.policy.checkpoint import build_policy
from mindmap.stages.train import make_optimizer
from mindmap.variants import build_config

# token counts per preset: (rgbd tokens, reconstruction tokens, feature dim C)
TOKENS = {"smoke": (16, 64, 8), "cpu": (81, 128, 64), "paper": (1024, 2048, 768)}
TASKS = {"arm": ("cube_stacking", 1, False), "humanoid": ("drill_in_box", 2, True)}


def timed(fn, repeats: int) -> tuple[float, float]:
    """(wall seconds, process CPU seconds) per call. On a shared machine the CPU time is what an
    idle machine's wall time would be (with 1 thread); wall time includes waiting for other jobs."""
    fn()  # warm-up
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - wall) / repeats, (time.process_time() - cpu) / repeats


def bench(preset: str, robot: str, iters: int, sample_repeats: int, width: int | None = None) -> dict:
    task, num_eef, has_head = TASKS[robot]
    widen = [f"model.embedding_dim={width}", f"model.num_heads={width // 15}"] if width else []
    cfg = build_config(task, "mindmap", 0, preset, widen)
    num_rgbd, num_mesh, C = TOKENS[preset]
    num_mesh = cfg.reconstruction.num_vertices if preset != "paper" else num_mesh
    from mindmap.registry import TASKS as REGISTRY
    workspace = REGISTRY.get(task).workspace
    torch.manual_seed(0)
    policy = build_policy(cfg, PolicyShape(C, num_eef, has_head, workspace))
    data = SyntheticDataset(cfg.train.batch_size, C, num_eef=num_eef, has_head=has_head, num_rgbd=num_rgbd,
                            num_mesh=num_mesh, workspace=workspace)
    batch = default_collate([data[i] for i in range(len(data))])
    optimizer, _ = make_optimizer(policy, cfg)
    gen = torch.Generator().manual_seed(0)

    def step():
        loss = policy.compute_loss(batch, gen)["total"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    (train_s, train_cpu) = timed(step, iters)
    one = {k: v[:1] for k, v in batch.items()}
    policy.eval()
    sampler, steps = cfg.diffusion.sampler, cfg.diffusion.inference_steps
    if (sampler, steps) == ("ddpm", cfg.diffusion.train_steps):  # the paper samples in full: compare DDIM-10
        sampler, steps = "ddim", 10
    fast, fast_cpu = timed(lambda: policy.sample(one, gen, sampler=sampler, steps=steps), sample_repeats)
    full, full_cpu = timed(lambda: policy.sample(one, gen, sampler="ddpm", steps=cfg.diffusion.train_steps),
                           sample_repeats)
    return dict(preset=preset, robot=robot, width=cfg.model.embedding_dim,
                params=describe_parameters(policy).split(" (")[0],
                batch=cfg.train.batch_size, tokens=f"{num_rgbd}+{num_mesh}", it_s=1 / train_s,
                it_s_cpu=1 / train_cpu, run_min=cfg.train.iterations * train_s / 60,
                run_min_cpu=cfg.train.iterations * train_cpu / 60, iterations=cfg.train.iterations,
                fast=f"{sampler}-{steps}", fast_s=fast, fast_cpu=fast_cpu,
                full=f"ddpm-{cfg.diffusion.train_steps}", full_s=full, full_cpu=full_cpu)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument("--robots", nargs="+", default=["arm", "humanoid"])
    parser.add_argument("--iters", type=int, default=10, help="timed training steps (paper: a fifth)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--widths", type=int, nargs="+", default=[None],
                        help="token widths D to time (multiples of 15; heads D / 15); default: the preset's")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, load average {os.getloadavg()[0]:.1f}")
    by = {}  # by: the first row of each (preset, robot), the one the others are compared with
    for preset in args.presets:
        for robot, width in ((robot, width) for robot in args.robots for width in args.widths):
            iters = max(1, args.iters // 5) if preset == "paper" else args.iters
            r = bench(preset, robot, iters, sample_repeats=1 if preset == "paper" else 3, width=width)
            first = by.setdefault((preset, robot), r)
            print(f"{r['preset']:6s} {r['robot']:8s} D={r['width']} {r['params']}, batch {r['batch']}, "
                  f"tokens {r['tokens']}: "
                  f"train {r['it_s']:.3g} it/s wall, {r['it_s_cpu']:.3g} it/s per CPU-second "
                  f"({r['iterations']} it = {r['run_min']:.1f} min wall, {r['run_min_cpu']:.1f} CPU-min); "
                  f"sample/keypose {r['full']} {r['full_s'] * 1e3:.0f} ms wall / {r['full_cpu'] * 1e3:.0f} ms CPU, "
                  f"{r['fast']} {r['fast_s'] * 1e3:.0f} / {r['fast_cpu'] * 1e3:.0f} ms "
                  f"(x{r['full_cpu'] / r['fast_cpu']:.1f} faster); train step x{first['it_s_cpu'] / r['it_s_cpu']:.2f} "
                  f"and fast sampling x{r['fast_cpu'] / first['fast_cpu']:.2f} the CPU time of D={first['width']}",
                  flush=True)
    for robot in args.robots:
        if ("cpu", robot) in by and ("paper", robot) in by:
            c, p = by[("cpu", robot)], by[("paper", robot)]
            print(f"load average {os.getloadavg()[0]:.1f}; ratio cpu/paper {robot} (CPU time): "
                  f"train it/s x{c['it_s_cpu'] / p['it_s_cpu']:.1f}, "
                  f"full sampling x{p['full_cpu'] / c['full_cpu']:.1f} faster")


if __name__ == "__main__":
    main()

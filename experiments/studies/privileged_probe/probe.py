"""Does privileged_camera lean on the robot arm in its external view? Offline next-keypose error on held-out
demo states with the external tokens that lie on the robot masked out, against the same number of other
external tokens masked (control), against all external tokens masked. One-off diagnostic (docs/findings.md,
2026-12-13); run from the repo root:

    .venv/bin/python experiments/studies/privileged_probe/probe.py CHECKPOINT_DIR DATASET_DIR DEMOS_DIR [SAMPLES]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from mindmap.data.dataset import KeyposeDataset
from mindmap.data.demo_file import read_episode
from mindmap.data.tokens import robot_cells
from mindmap.policy.checkpoint import load_policy
from mindmap.reproducible import reproducible_numerics


def main(checkpoint: Path, dataset: Path, demos: Path, samples: int = 96) -> None:
    reproducible_numerics(1)
    policy, cfg = load_policy(checkpoint)
    data = KeyposeDataset(dataset, "val", cfg.train.val_fraction)
    seeds = []
    for s in data.episodes:
        with np.load(dataset / f"episode_{s:07d}.npz") as z:
            seeds += [s] * len(z["frame"])
    index = np.random.default_rng(0).choice(len(data), min(len(data), samples), replace=False)
    items = [data[int(i)] for i in index]
    batch = {k: torch.stack([item[k] for item in items]) for k in items[0]}
    n = batch["ext_mask"].shape[1]
    h = w = int(round(n ** 0.5))
    episodes = {s: read_episode(demos / f"episode_{s:07d}.h5") for s in set(seeds[int(i)] for i in index)}
    robot = torch.as_tensor(np.stack([robot_cells(episodes[seeds[int(i)]].external.robot_mask[int(data.arrays["frame"][i])], h, w)
                                      for i in index]))
    valid = batch["ext_mask"]
    rng = np.random.default_rng(1)
    control = valid.clone()
    for b in range(len(index)):  # as many other valid tokens as there are valid robot tokens
        k = int((robot[b] & valid[b]).sum())
        others = np.flatnonzero((valid[b] & ~robot[b]).numpy())
        control[b, rng.choice(others, min(k, len(others)), replace=False)] = False
    variants = {"all tokens": valid, "robot tokens masked": valid & ~robot,
                "as many other tokens masked": control, "all external tokens masked": torch.zeros_like(valid)}
    print(f"checkpoint `{checkpoint.name}`, {len(index)} held-out samples, DDPM-25, noise seed 0; "
          f"valid external tokens per sample {valid.sum(1).float().mean():.1f}, of them on the robot "
          f"{(valid & robot).sum(1).float().mean():.1f}\n")
    print("| external tokens | position error median (cm) | p90 (cm) | closedness accuracy |\n|---|---|---|---|")
    for name, mask in variants.items():
        b = dict(batch, ext_mask=mask)
        with torch.inference_mode():
            out = policy.sample(b, generator=torch.Generator().manual_seed(0), sampler="ddpm", steps=25)
        err = (out["pos"] - b["target_pos"])[:, 0].norm(dim=-1) * 100
        closed = ((out["closedness"] > 0.5).float() == b["target_closedness"]).float().mean()
        print(f"| {name} | {err.median():.1f} | {err.quantile(0.9):.1f} | {closed:.2f} |", flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), *(int(a) for a in sys.argv[4:5]))

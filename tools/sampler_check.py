"""Offline keypose accuracy of a checkpoint per sampler: sample the next keypose for dataset samples
(no simulator) and compare with the demonstrated target.

    python tools/sampler_check.py --checkpoint runs/train/<dir> --dataset runs/dataset/<dir> \
        --samplers ddim:10 ddim:100 ddpm:25 ddpm:100 --out results/sampler_check/<name>.md

Prints, per sampler and split: median and 90th-percentile position error (cm, world metres x 100,
first end effector), closedness accuracy and the sampling time. The same fixed samples and noise
seed are used for every sampler, so the rows differ only by the sampler.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mindmap.atomic import atomic_write_text
from mindmap.data.dataset import KeyposeDataset
from mindmap.train import load_policy


def measure(policy, batch: dict, sampler: str, steps: int) -> dict:
    start = time.perf_counter()
    out = policy.sample(batch, generator=torch.Generator().manual_seed(0), sampler=sampler, steps=steps)
    error = (out["pos"] - batch["target_pos"])[:, 0].norm(dim=-1) * 100
    closed = ((out["closedness"] > 0.5).float() == batch["target_closedness"]).float().mean()
    return dict(median=float(error.median()), p90=float(error.quantile(0.9)), closedness=float(closed),
                seconds=time.perf_counter() - start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--samplers", nargs="+", default=["ddim:10", "ddpm:25", "ddpm:100"], help="name:steps")
    parser.add_argument("--splits", nargs="+", default=["val", "train"])
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    try:
        samplers = [(name, int(steps)) for name, steps in (s.split(":") for s in args.samplers)]
    except ValueError:
        print(f"--samplers {args.samplers}: expected name:steps, e.g. ddpm:25", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    policy, cfg = load_policy(args.checkpoint)
    lines = [f"checkpoint `{args.checkpoint.name}`, {args.samples} samples per split, noise seed 0", "",
             "| split | sampler | position error median (cm) | p90 (cm) | closedness accuracy | time (s) |",
             "|---|---|---|---|---|---|"]
    for split in args.splits:
        data = KeyposeDataset(args.dataset, split, cfg.train.val_fraction)
        index = np.random.default_rng(0).choice(len(data), min(len(data), args.samples), replace=False)
        items = [data[int(i)] for i in index]
        batch = {k: torch.stack([item[k] for item in items]) for k in items[0]}
        for name, steps in samplers:
            r = measure(policy, batch, name, steps)
            lines.append(f"| {split} | {name}-{steps} | {r['median']:.1f} | {r['p90']:.1f} | {r['closedness']:.2f} "
                         f"| {r['seconds']:.1f} |")
            print(lines[-1], flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""stick_in_bin: which hand does a checkpoint pick, offline, at the decision that fixes the bin's side?

The expert's first approach keypose (mindmap/tasks/humanoid/expert.py `pick`) raises the hand on the bin's side and
turns the head back to 0 in one keypose, so it is decided on the frame where the scan to -80 deg (right) was
reached. A bin on the right is in view then; a bin on the left is not, and only the earlier +80 deg frame showed it.
From then on the raised hand carries the side in the proprioceptive history, so a memory-less policy can get the
side right by reading (right) or inferring from absence (left), but not the bin's exact place.

For every episode of the split: the first sample whose last reached keypose looks right (head yaw < -1 rad) and
whose target looks ahead (|yaw| < 0.2 rad); the chosen hand is the effector whose target moves most from its
last position, demonstrated against sampled (DDPM-25, `--draws` noise seeds). End effectors are (right, left).

    .venv/bin/python experiments/studies/phase_check/hand_choice.py DATASET CHECKPOINT [CHECKPOINT ...] [--split val] [--draws 20]
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from mindmap.data.dataset import KeyposeDataset
from mindmap.policy.checkpoint import load_policy

ARMS = ("right", "left")


def decision_batch(dataset: KeyposeDataset) -> dict:
    """One sample per episode: the first with history yaw < -1 rad and target yaw within 0.2 rad of ahead."""
    a, frames = dataset.arrays, dataset.arrays["frame"]
    episode = np.cumsum(np.r_[True, frames[1:] <= frames[:-1]])  # frame numbers restart with each episode
    hit = (a["history_head_yaw"][:, -1] < -1.0) & (np.abs(a["target_head_yaw"]) < 0.2)
    first = [int(np.flatnonzero(hit & (episode == e))[0]) for e in np.unique(episode[hit])]
    picks = [dataset[i] for i in first]
    return {k: torch.stack([p[k] for p in picks]) for k in picks[0]}


def moving_arm(target_pos: torch.Tensor, last_pos: torch.Tensor) -> torch.Tensor:
    return (target_pos - last_pos).norm(dim=-1).argmax(dim=-1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--split", default="val", choices=("train", "val", "all"))
    parser.add_argument("--draws", type=int, default=20, help="noise seeds per decision")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"dataset `{args.dataset.name}`, split {args.split}, {args.draws} DDPM-25 draws per decision\n")
    print("| checkpoint | decisions (bin right / left) | correct hand, bin right (in view) | correct hand, bin left (not in view) |")
    print("|---|---|---|---|")
    for checkpoint in args.checkpoints:
        policy, cfg = load_policy(checkpoint)
        batch = decision_batch(KeyposeDataset(args.dataset, args.split, cfg.train.val_fraction))
        last = batch["history_pos"][:, -1]
        truth = moving_arm(batch["target_pos"], last)
        hits = torch.zeros(len(truth))
        for seed in range(args.draws):
            out = policy.sample(batch, generator=torch.Generator().manual_seed(seed), sampler="ddpm", steps=25)
            hits += (moving_arm(out["pos"], last) == truth).float()
        cells = []
        for arm in range(len(ARMS)):
            pick = truth == arm
            cells.append(f"{int(hits[pick].sum())}/{int(pick.sum()) * args.draws}" if pick.any() else "-")
        print(f"| `{checkpoint.name}` | {int((truth == 0).sum())} / {int((truth == 1).sum())} | {cells[0]} | {cells[1]} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

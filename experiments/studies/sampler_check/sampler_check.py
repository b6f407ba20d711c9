"""Offline keypose accuracy of a checkpoint per sampler: sample the next keypose for dataset samples
(no simulator) and compare with the demonstrated target.

    python experiments/studies/sampler_check/sampler_check.py --checkpoint runs/train/<dir> --dataset runs/dataset/<dir> \
        --samplers ddim:10 ddim:100 ddpm:25 ddpm:100 --out results/sampler_check/<name>.md

Prints, per sampler and split: median and 90th-percentile position error (cm, world metres x 100, of
the acting end effector: the one closed in the target or the last history step, else the one that
moves most), its rotation error (deg, the geodesic angle between the sampled and the demonstrated
rotation), closedness accuracy and the sampling time. The same fixed samples and noise seed are
used for every sampler, so the rows differ only by the sampler. `--by-phase` adds a row per phase of
the acting hand (reach: open -> open, grasp: open -> closed, carry: closed -> closed, release:
closed -> open; look: the head turns by more than 0.1 rad), e.g. to see whether the release keypose over
an out-of-view bin is what fails. Head-yaw error is in degrees (humanoid tasks). "Step covered" is how much of
the demonstrated move the sampled keypose makes: its displacement from the last history keypose projected on
the demonstrated one, as a fraction of it (1: all the way, 0.5: half, so the hand would creep in by halves),
median over samples whose acting hand moves more than MIN_MOVE.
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
from mindmap.policy.checkpoint import load_policy
from mindmap.policy.geometry import rot6d_to_matrix

PHASES = ("reach", "grasp", "carry", "release", "look")
MIN_MOVE = 0.02  # metres: shorter demonstrated moves give no meaningful step fraction


def acting_eef(batch: dict) -> torch.Tensor:
    """(B,) index of the end effector that acts: closed now or next, else the one whose target moves most."""
    was, will = batch["history_closedness"][:, -1] > 0.5, batch["target_closedness"] > 0.5
    moves = (batch["target_pos"] - batch["history_pos"][:, -1]).norm(dim=-1)
    score = (was | will).float() * 10 + moves  # a closed hand outranks any move (< 10 m)
    return score.argmax(dim=1)


def phase_of(batch: dict, eef: torch.Tensor) -> list[str]:
    """The acting hand's phase; "look" where the head turns (> 0.1 rad) instead."""
    rows = torch.arange(len(eef))
    was = batch["history_closedness"][rows, -1, eef] > 0.5
    will = batch["target_closedness"][rows, eef] > 0.5
    turns = ((batch["target_head_yaw"] - batch["history_head_yaw"][:, -1]).abs() > 0.1 if "target_head_yaw" in batch
             else torch.zeros(len(eef), dtype=torch.bool))
    by_closedness = {(False, False): "reach", (False, True): "grasp", (True, True): "carry", (True, False): "release"}
    return ["look" if t else by_closedness[bool(w), bool(n)] for w, n, t in zip(was, will, turns)]


def rotation_error(rot6d: torch.Tensor, target_rot6d: torch.Tensor) -> torch.Tensor:
    """(...,) geodesic angle in degrees between two (..., 6) rotations (first two matrix columns)."""
    relative = rot6d_to_matrix(rot6d).transpose(-1, -2) @ rot6d_to_matrix(target_rot6d)
    cos = ((relative.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.acos(cos))


def step_covered(sampled_pos: torch.Tensor, batch: dict, eef: torch.Tensor) -> torch.Tensor:
    """(B,) fraction of the demonstrated move of hand `eef` (from the last history keypose to the target) that
    the sampled position makes along it; NaN where the demonstrated move is under MIN_MOVE."""
    rows = torch.arange(len(eef))
    start = batch["history_pos"][rows, -1, eef]
    demonstrated = batch["target_pos"][rows, eef] - start
    length = demonstrated.norm(dim=-1)
    fraction = ((sampled_pos[rows, eef] - start) * demonstrated).sum(-1) / length.clamp_min(1e-9) ** 2
    return torch.where(length > MIN_MOVE, fraction, torch.full_like(fraction, float("nan")))


def measure(policy, batch: dict, sampler: str, steps: int) -> tuple[torch.Tensor, ...]:
    """Per sample: acting-hand position error (cm), its rotation error (deg), closedness hit, head-yaw error
    (degrees, 0 without a head), step covered (NaN for short moves); and the sampling time (s)."""
    start = time.perf_counter()
    out = policy.sample(batch, generator=torch.Generator().manual_seed(0), sampler=sampler, steps=steps)
    seconds = time.perf_counter() - start
    rows, eef = torch.arange(len(batch["target_pos"])), acting_eef(batch)
    error = (out["pos"] - batch["target_pos"])[rows, eef].norm(dim=-1) * 100
    rotation = rotation_error(out["rot6d"][rows, eef], batch["target_rot6d"][rows, eef])
    closed = ((out["closedness"] > 0.5).float() == batch["target_closedness"]).all(dim=1).float()
    yaw = (out["head_yaw"] - batch["target_head_yaw"]).abs().rad2deg() if "target_head_yaw" in batch \
        else torch.zeros(len(error))
    return error, rotation, closed, yaw, step_covered(out["pos"], batch, eef), seconds


def summary(error: torch.Tensor, rotation: torch.Tensor, closed: torch.Tensor, yaw: torch.Tensor,
            covered: torch.Tensor) -> str:
    moves = covered[~covered.isnan()]
    step = f"{float(moves.median()):.2f} ({len(moves)})" if len(moves) else "-"
    return (f"{len(error)} | {float(error.median()):.1f} | {float(error.quantile(0.9)):.1f} "
            f"| {float(rotation.median()):.1f} | {float(rotation.quantile(0.9)):.1f} | {float(closed.mean()):.2f}"
            f" | {float(yaw.median()):.1f} | {float(yaw.quantile(0.9)):.1f} | {step}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--samplers", nargs="+", default=["ddim:10", "ddpm:25", "ddpm:100"], help="name:steps")
    parser.add_argument("--splits", nargs="+", default=["val", "train"])
    parser.add_argument("--samples", type=int, default=64, help="per split; 0: all of it")
    parser.add_argument("--by-phase", action="store_true", help="add a row per phase of the acting hand")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    try:
        samplers = [(name, int(steps)) for name, steps in (s.split(":") for s in args.samplers)]
    except ValueError:
        print(f"--samplers {args.samplers}: expected name:steps, e.g. ddpm:25", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    policy, cfg = load_policy(args.checkpoint)
    lines = [f"checkpoint `{args.checkpoint.name}`, {args.samples or 'all'} samples per split, noise seed 0", "",
             "| split | sampler | phase | samples | position error median (cm) | p90 (cm) "
             "| rotation error median (deg) | p90 (deg) | closedness accuracy "
             "| head yaw error median (deg) | p90 (deg) | step covered median (moves > 2 cm) | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for split in args.splits:
        data = KeyposeDataset(args.dataset, split, cfg.train.val_fraction)
        count = len(data) if args.samples <= 0 else min(len(data), args.samples)
        index = np.random.default_rng(0).choice(len(data), count, replace=False)
        items = [data[int(i)] for i in index]
        batch = {k: torch.stack([item[k] for item in items]) for k in items[0]}
        phases = np.array(phase_of(batch, acting_eef(batch)))
        for name, steps in samplers:
            error, rotation, closed, yaw, covered, seconds = measure(policy, batch, name, steps)
            first = len(lines)
            lines.append(f"| {split} | {name}-{steps} | all | {summary(error, rotation, closed, yaw, covered)} "
                         f"| {seconds:.1f} |")
            for phase in PHASES if args.by_phase else ():
                pick = torch.from_numpy(phases == phase)
                if pick.any():
                    rows = summary(error[pick], rotation[pick], closed[pick], yaw[pick], covered[pick])
                    lines.append(f"| {split} | {name}-{steps} | {phase} | {rows} | |")
            print("\n".join(lines[first:]), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

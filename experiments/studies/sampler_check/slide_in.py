"""Offline, on drill validation samples whose demonstrated move is the side grasp's slide-in (acting hand open to
open, more than 6 cm along its palm normal, under 3 cm across it): the step covered (experiments/studies/sampler_check/sampler_check.py) of
the DDPM-25 keypose, and whether it closes the hand. 2026-12-18: is the closed-loop creep already there offline?

    .venv/bin/python experiments/studies/sampler_check/slide_in.py runs/train/<dir> runs/dataset/<dir>
"""
import sys

import numpy as np
import sampler_check as sc  # noqa: E402  (this directory is on the path when run as a script)
import torch

from mindmap.data.dataset import KeyposeDataset
from mindmap.policy.checkpoint import load_policy
from mindmap.tasks.humanoid.expert import GRASP_YAW, palm_normal
from mindmap.tasks.humanoid.gr1 import ARMS

torch.set_num_threads(1)
policy, cfg = load_policy(sys.argv[1])
data = KeyposeDataset(sys.argv[2], "val", cfg.train.val_fraction)
items = [data[i] for i in range(len(data))]
batch = {k: torch.stack([it[k] for it in items]) for k in items[0]}
eef = sc.acting_eef(batch)
ph = np.array(sc.phase_of(batch, eef))
rows = torch.arange(len(eef))
move = batch["target_pos"][rows, eef] - batch["history_pos"][rows, -1, eef]
n = torch.tensor(np.stack([palm_normal(ARMS[e], GRASP_YAW[ARMS[e]]) for e in eef.tolist()]), dtype=torch.float32)
along = (move * n).sum(-1)
slide = torch.from_numpy(ph == "reach") & (along > 0.06) & ((move - along[:, None] * n).norm(dim=-1) < 0.03)
idx = slide.nonzero().flatten()
print("val", len(data), "slide-in samples", len(idx))
sub = {k: v[idx] for k, v in batch.items()}
out = policy.sample(sub, generator=torch.Generator().manual_seed(0), sampler="ddpm", steps=25)
cov = sc.step_covered(out["pos"], sub, eef[idx])
print("step covered", np.round(np.sort(cov.numpy()), 2))
print("closedness predicted closed:", (out["closedness"][torch.arange(len(idx)), eef[idx]] > 0.5).sum().item())

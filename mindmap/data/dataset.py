"""A built dataset directory read back (see mindmap.stages.dataset for its layout, mindmap.data.sample for a sample).

Each item is a dict of float32 / bool tensors in the schema of mindmap.data.sample; shapes are
fixed per dataset: rgbd (Nr = h*w feature pixels), mesh (Nm = reconstruction.num_vertices),
ext (Ne = h*w, only when the dataset was built with the external camera).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset


def load_meta(dataset_dir: Path) -> dict:
    return json.loads((Path(dataset_dir) / "meta.json").read_text())


def split_episodes(seeds: list[int], val_fraction: float) -> tuple[list[int], list[int]]:
    """Deterministic split by episode: the last ceil(val_fraction * n) seeds (sorted) validate."""
    seeds = sorted(seeds)
    n_val = min(len(seeds) - 1, int(np.ceil(val_fraction * len(seeds)))) if len(seeds) > 1 else 0
    return seeds[:len(seeds) - n_val], seeds[len(seeds) - n_val:]


class KeyposeDataset(Dataset):
    def __init__(self, dataset_dir: str | Path, split: str = "train", val_fraction: float = 0.1):
        if split not in ("train", "val", "all"):
            raise ValueError(f"split={split!r}: expected 'train', 'val' or 'all'")
        self.dir = Path(dataset_dir)
        self.meta = load_meta(self.dir)
        train, val = split_episodes(self.meta["episodes"], val_fraction)
        seeds = {"train": train, "val": val, "all": sorted(self.meta["episodes"])}[split]
        self.episodes = seeds
        arrays: dict[str, list] = {}
        for seed in seeds:  # the cpu preset's datasets are tens of MB: hold them in memory
            with np.load(self.dir / f"episode_{seed:07d}.npz") as data:
                for key in data.files:
                    arrays.setdefault(key, []).append(data[key])
        self.arrays = {k: np.concatenate(v) for k, v in arrays.items()}
        self.length = len(self.arrays["frame"]) if self.arrays else 0

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        item = {}
        for key, value in self.arrays.items():
            if key == "frame":
                continue
            v = np.asarray(value[index])  # 0-d for scalars such as target_head_yaw
            item[key] = torch.from_numpy(v.copy() if v.dtype == bool else v.astype(np.float32))
        return item

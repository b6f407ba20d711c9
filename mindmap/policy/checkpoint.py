"""The policy's own checkpoint I/O: save atomically, load on any device, refuse a damaged file by name.

A checkpoint is a torch zip holding {model, config, meta, iteration, ...}; meta is the PolicyShape
(mindmap.data.sample) that rebuilding the network needs. Evaluation loads through here and never imports training.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import torch

from mindmap.config import ExperimentConfig
from mindmap.config_io import from_dict, load_config
from mindmap.data.sample import PolicyShape
from mindmap.errors import CorruptFileError
from mindmap.policy.model import Policy


def build_policy(cfg: ExperimentConfig, shape: PolicyShape) -> Policy:
    return Policy(cfg.model, cfg.diffusion, shape.feature_dim, shape.num_eef, shape.has_head, shape.workspace)


def save_checkpoint(state: dict, path: Path) -> None:
    """torch.save to a tmp file beside `path`, then rename: a kill leaves the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict:
    """The state saved at `path`; CorruptFileError naming it when the file is truncated or its bytes changed
    (every record's CRC-32 in the zip is checked: torch.load alone reads flipped tensor bytes silently)."""
    path = Path(path)
    if not path.is_file():
        raise CorruptFileError(f"{path}: no checkpoint there")
    advice = "delete it (or its training directory) and rerun to train it again"
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
        if bad is not None:
            raise CorruptFileError(f"{path}: corrupt checkpoint (record {bad} fails its CRC check); {advice}")
        return torch.load(path, map_location=map_location, weights_only=False)
    except CorruptFileError:
        raise
    except Exception as err:  # truncated zips, damaged pickles: torch and zipfile raise many types
        raise CorruptFileError(f"{path}: corrupt checkpoint ({type(err).__name__}: {str(err)[:200]}); "
                               f"{advice}") from None


def load_policy(checkpoint_dir, which: str = "best") -> tuple[Policy, ExperimentConfig]:
    """The trained policy (eval mode, on the CPU) from checkpoint_dir/{which}.pt, and its config."""
    directory = Path(checkpoint_dir)
    state = load_checkpoint(directory / f"{which}.pt")
    cfg = from_dict(state["config"]) if "config" in state else load_config(directory)
    policy = build_policy(cfg, PolicyShape.from_meta(state["meta"]))
    policy.load_state_dict(state["model"])
    return policy.eval(), cfg

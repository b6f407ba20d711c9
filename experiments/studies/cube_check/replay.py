"""Shared start of the cube_check replay probes: `SCRIPT runs/train/<dir> N` -> the policy as evaluation builds
it, and the evaluation's first N seeds (eval.seed_offset + i), each replay being the logged episode."""
import sys
from pathlib import Path

from mindmap.report.decisions import load_actor


def open_replay():
    """(cfg, env, actor, seeds) for the checkpoint and episode count on the command line; prints the table's title."""
    checkpoint, episodes = Path(sys.argv[1]), int(sys.argv[2])
    cfg, env, actor = load_actor(checkpoint, probe=False)
    seeds = [cfg.eval.seed_offset + i for i in range(episodes)]
    print(f"checkpoint `{checkpoint.name}`, seeds {seeds[0]}-{seeds[-1]}\n")
    return cfg, env, actor, seeds

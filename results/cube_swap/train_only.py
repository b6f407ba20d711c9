"""Rebuild the published cube checkpoints without evaluating them (their rows are in results/paper): demos ->
dataset -> the cpu protocol's two training stages (3000, then 9000 warm-started), into the config-hash cache, so
the directories are the ones the sweep made.

    .venv/bin/python results/cube_swap/train_only.py VARIANT SEED [--cache runs]
"""
import argparse
from pathlib import Path

from mindmap.pipeline import train_stage
from mindmap.sweep import warm_started
from mindmap.variants import WARM_START_ITERATIONS, build_config

if __name__ == "__main__":  # demo workers are spawned processes that import this file
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("variant")
    parser.add_argument("seed", type=int)
    parser.add_argument("--cache", type=Path, default=Path("runs"))
    args = parser.parse_args()
    cfg = build_config(task="cube_stacking", variant=args.variant, seed=args.seed, preset="cpu")
    train_stage(cfg, args.cache)
    print(train_stage(warm_started(cfg, WARM_START_ITERATIONS["cpu"], args.cache), args.cache), flush=True)

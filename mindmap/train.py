"""Train one run's policy: `python -m mindmap.train --task T --variant V --seed S [--preset P] [--set k=v]`.

Its demos and dataset are made or reused in the stage cache first (mindmap.pipeline.train_stage).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_config_arguments, entry_point, load_imports
from mindmap.pipeline import train_stage
from mindmap.variants import build_config


@entry_point
def main(argv=None) -> int:
    """CLI: python -m mindmap.train --task T --variant V --seed S [--preset P] [--set k=v] [--cache DIR]."""

    parser = argparse.ArgumentParser(prog="python -m mindmap.train", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cube_stacking")
    parser.add_argument("--variant", default="mindmap")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", type=Path, default=Path("runs"),
                        help="stage cache root: demos and dataset are made or reused below it (default runs/)")
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    load_imports(args)
    cfg = build_config(args.task, args.variant, args.seed, args.preset, args.overrides)
    print(f"checkpoint: {train_stage(cfg, args.cache)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

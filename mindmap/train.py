"""Train one run's policy, without evaluating it, into the stage cache where a sweep finds it:

    python -m mindmap.train --task T --variant V --seed S [--preset P] [--set k=v] [--warm-start N ...]
    torchrun --nproc_per_node 2 -m mindmap.train ...   # DistributedDataParallel (or --nproc-per-node 2)

Its demos and dataset are made or reused first, then its training stages as the sweep trains them (the cpu
preset: 3000 iterations, then 9000 more warm-started from them; mindmap.sweeps.warm_start).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_config_arguments, add_runtime_arguments, add_warm_start_argument, entry_point, load_imports
from mindmap.distributed import current_world
from mindmap.pipeline import train_stage
from mindmap.sweeps.warm_start import stage_schedule, training_stages
from mindmap.variants import build_config


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.train", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cube_stacking")
    parser.add_argument("--variant", default="mindmap")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", type=Path, default=Path("runs"),
                        help="stage cache root: demos and dataset are made or reused below it (default runs/)")
    add_config_arguments(parser)
    add_runtime_arguments(parser, training=True, evaluation=False)
    add_warm_start_argument(parser, "the run")
    args = parser.parse_args(argv)
    load_imports(args)
    cfg = build_config(args.task, args.variant, args.seed, args.preset, args.overrides)
    for stage in training_stages(cfg, stage_schedule(args.warm_start, cfg.preset, cfg.task.name), args.cache):
        checkpoint = train_stage(stage, args.cache)
    if current_world().is_main:
        print(f"checkpoint: {checkpoint}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

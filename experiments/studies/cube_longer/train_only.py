"""Train one run of the cpu protocol without evaluating it: demos -> dataset -> training, into the config-hash cache,
so the directories are the ones `python -m mindmap.sweep` makes (and a later sweep evaluates them without training
again). As the sweep: in stages (the preset's iterations, then each of variants.warm_start_schedule's more,
warm-started) unless a --set train.init_from makes this run a later stage itself. Rebuilds a published checkpoint on a machine
whose runs/ is gone, for the replay tools (experiments/studies/grasp_check/grasp_check.py, experiments/studies/cube_swap/swap_test.py).

    .venv/bin/python experiments/studies/cube_longer/train_only.py --task cube_stacking --variant mindmap --seed 1
    .venv/bin/python experiments/studies/cube_longer/train_only.py --task cube_stacking --variant mindmap --seed 1 \
        --set train.iterations=12000 --set train.init_from=runs/train/<dir>     # results/cube_longer's checkpoints
"""
import argparse
from pathlib import Path

from mindmap.cli import add_config_arguments, entry_point, load_imports
from mindmap.pipeline import train_stage
from mindmap.sweeps.warm_start import training_stages
from mindmap.variants import build_config, warm_start_schedule


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True)
    parser.add_argument("--variant", required=True)
    parser.add_argument("--seed", type=int, required=True)
    add_config_arguments(parser)
    parser.add_argument("--cache", type=Path, default=Path("runs"))
    args = parser.parse_args(argv)
    load_imports(args)
    cfg = build_config(task=args.task, variant=args.variant, seed=args.seed, preset=args.preset,
                       overrides=args.overrides)
    for stage in training_stages(cfg, warm_start_schedule(cfg.preset, cfg.task.name), args.cache):
        out = train_stage(stage, args.cache)
    print(out, flush=True)
    return 0


if __name__ == "__main__":  # demo and dataset workers are spawned processes that import this file
    raise SystemExit(main())

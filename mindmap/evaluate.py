"""Closed-loop evaluation of a checkpoint, the scripted expert or an idle robot.

    python -m mindmap.evaluate --task cube_stacking --checkpoint runs/train/<dir> --episodes 50
    python -m mindmap.evaluate --task cube_stacking --actor expert --episodes 20 --preset smoke
    python -m mindmap.evaluate --checkpoint pretrained/mug_in_drawer-mindmap-s0 --episodes 1 --record runs/recordings

Actors: `policy` (a checkpoint), `expert` (the scripted expert, checks the harness and the task),
`idle` (holds the start pose: a no-memory sanity baseline that must score 0).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_config_arguments, add_runtime_arguments, entry_point, load_imports
from mindmap.errors import ConfigError
from mindmap.stages.evaluate import ACTORS, checkpoint_config, evaluate, failure_counts
from mindmap.variants import build_config


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", help="task name (default: the checkpoint's)")
    parser.add_argument("--checkpoint", type=Path, help="checkpoint directory (with config.json)")
    parser.add_argument("--actor", default="policy", choices=ACTORS)
    parser.add_argument("--episodes", type=int, help="episodes (default eval.episodes)")
    parser.add_argument("--out", type=Path, help="per-episode CSV to write")
    parser.add_argument("--record", type=Path, metavar="DIR",
                        help="also write each episode to DIR as a rerun recording (.rrd; needs the viz extra): "
                             "open them with python -m mindmap.view DIR")
    add_config_arguments(parser)
    add_runtime_arguments(parser, training=False, evaluation=True)
    args = parser.parse_args(argv)
    load_imports(args)
    overrides = list(args.overrides) + ([f"eval.episodes={args.episodes}"] if args.episodes is not None else [])
    if args.actor == "policy":
        if args.checkpoint is None:
            raise ConfigError("--checkpoint is required for --actor policy")
        cfg = checkpoint_config(args.checkpoint, overrides)
        if args.task and args.task != cfg.task.name:
            raise ConfigError(f"--task {args.task}: the checkpoint was trained on {cfg.task.name}")
    else:
        cfg = build_config(task=args.task or "cube_stacking", preset=args.preset, overrides=overrides)
    record_with = None
    if args.record:
        from mindmap.report.recorders import recorder_for
        record_with = recorder_for(cfg, args.actor, args.record)
    results = evaluate(cfg, args.actor, args.checkpoint, out_csv=args.out, record_with=record_with)
    wins = sum(r.success for r in results)
    reasons = failure_counts(results)
    print(f"{cfg.task.name} {args.actor}: {wins}/{len(results)} successes ({100 * wins / len(results):.0f} %)"
          f"; failures: {reasons or 'none'}")
    if args.record:
        print(f"recordings in {args.record}: python -m mindmap.view {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

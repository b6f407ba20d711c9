"""Rollout strips: the ego view at each decision of a closed-loop episode, with the keypose the policy
chose projected into it (green: gripper to close, red: to open), for one success and one failure.

    python tools/rollout_strip.py --checkpoint runs/train/<dir> --out results/rollouts/mug_in_drawer.png

Seeds eval.seed_offset + i are tried in order (at most --tries) until one success and one failure are
found; a row is drawn for each found. A keypose behind the camera or outside the image is not drawn.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import entry_point
from mindmap.config import ConfigError
from mindmap.report.decisions import DecisionLog
from mindmap.report.rollout_strip import draw, project  # noqa: F401  (project: tests use it from here)
from mindmap.stages.evaluate import checkpoint_config, make_actor, run_episode


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--tries", type=int, default=10)
    parser.add_argument("--columns", type=int, default=14, help="decisions drawn per row, the first ones (default 14)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="eval or sampler override, e.g. --set eval.max_steps=300")
    args = parser.parse_args(argv)
    if args.columns < 1:
        raise ConfigError(f"--columns {args.columns}: expected at least 1 decision per row")
    cfg = checkpoint_config(args.checkpoint, args.overrides)
    env, actor = make_actor(cfg, "policy", args.checkpoint, policy_actor=DecisionLog)
    found: dict[bool, tuple] = {}
    try:
        for i in range(args.tries):
            seed = cfg.eval.seed_offset + i
            result = run_episode(env, actor, seed, cfg)
            if result.success not in found:
                reason = "success" if result.success else result.failure_reason
                found[result.success] = (f"seed {seed}: {reason}", list(actor.decisions))
                print(f"seed {seed}: {reason}, {result.decisions} decisions, {result.steps} steps")
            if len(found) == 2:
                break
    finally:
        env.close()
    rows = [found[k] for k in (True, False) if k in found]
    draw(rows, args.out, f"{cfg.task.name} {cfg.variant}: ego view at each decision, circle = chosen keypose",
         max_cols=args.columns)
    print(f"wrote {args.out} ({', '.join(label for label, _ in rows)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluate a `privileged_camera` checkpoint with its external camera's tokens frozen at each episode's first decision.

    python experiments/studies/privileged_frozen/frozen_external_eval.py --checkpoint runs/train/mug_in_drawer-privileged_camera-s1-XXXX \
        --episodes 50 --out results/privileged_frozen/mug_in_drawer-s1-frozen.csv

The external camera is the privileged variant's stand-in for memory: a fixed view of the whole workspace, rendered
afresh at every decision. Frozen, it still shows where everything started (the targets, the objects) but no longer
the arm, the held object or anything the episode changed. Against the checkpoint's own sweep row on the same held-out
seeds (eval.seed_offset + i, same sampling noise), this says how much of its closed-loop success comes from watching
the episode unfold rather than from knowing the initial scene. A killed run resumes.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import entry_point
from mindmap.config import ConfigError
from mindmap.stages.evaluate import PolicyActor, checkpoint_config, evaluate, failure_counts


class FrozenExternalActor(PolicyActor):
    """PolicyActor whose external tokens are those of the episode's first decision, reused at every later one."""

    def reset(self, seed):
        self.frozen = None
        super().reset(seed)

    def external_stream(self):
        if self.frozen is None:
            self.frozen = super().external_stream()
        return self.frozen


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a finished privileged_camera train stage")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--out", type=Path, required=True, help="per-episode CSV (resumed if it exists)")
    args = parser.parse_args(argv)
    cfg = checkpoint_config(args.checkpoint, [])
    if not cfg.model.external_camera:
        raise ConfigError(f"--checkpoint {args.checkpoint}: trained without an external camera "
                          "(model.external_camera false); only a privileged_camera checkpoint has tokens to freeze")
    results = evaluate(cfg, "policy", args.checkpoint, args.episodes, args.out, resume=True,
                       policy_actor=FrozenExternalActor)
    wins = sum(r.success for r in results)
    print(f"{args.checkpoint.name} with external tokens frozen at the first decision: {wins}/{len(results)}; "
          f"failures: {failure_counts(results) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

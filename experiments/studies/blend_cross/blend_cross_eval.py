"""Evaluate a checkpoint with its map updated by another feature rule than in training: a deliberate mismatch.

    python experiments/studies/blend_cross/blend_cross_eval.py --checkpoint runs/train/mug_in_drawer-mindmap-s1-XXXX --blend-alpha 0.1 \
        --episodes 50 --out results/blend_cross/mindmap-s1-with-ema-maps.csv

`python -m mindmap.evaluate` refuses to change a checkpoint's reconstruction.* fields, since tokens must be built as
in training. This diagnostic changes exactly one, reconstruction.blend_alpha (1.0: overwrite, `mindmap`; 0.1: the
EMA of `feature_blending`), to tell what the update rule does at test time from what training on it did. The
episodes (seeds eval.seed_offset + i) are those of the checkpoint's own sweep evaluation; a killed run resumes.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from mindmap.cli import entry_point
from mindmap.config import ConfigError
from mindmap.stages.evaluate import checkpoint_config, evaluate, failure_counts


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a finished train stage directory")
    parser.add_argument("--blend-alpha", type=float, required=True, help="the map's EMA weight, in (0, 1]")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--out", type=Path, required=True, help="per-episode CSV (resumed if it exists)")
    args = parser.parse_args(argv)
    if not 0.0 < args.blend_alpha <= 1.0:
        raise ConfigError(f"--blend-alpha {args.blend_alpha}: allowed is 0 < alpha <= 1")
    trained = checkpoint_config(args.checkpoint, [])
    cfg = replace(trained, reconstruction=replace(trained.reconstruction, blend_alpha=args.blend_alpha))
    results = evaluate(cfg, "policy", args.checkpoint, args.episodes, args.out, resume=True)
    wins = sum(r.success for r in results)
    print(f"{args.checkpoint.name}, trained with blend_alpha {trained.reconstruction.blend_alpha}, evaluated with "
          f"{args.blend_alpha}: {wins}/{len(results)}; failures: {failure_counts(results) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

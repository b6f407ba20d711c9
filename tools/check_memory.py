"""Check that a task needs memory (the cue is seen before the decision, hidden during it) and its expert succeeds.

    python tools/check_memory.py --task mug_in_drawer --episodes 50
"""
from __future__ import annotations

import argparse
import sys

from mindmap.cli import add_verbosity_arguments, apply_verbosity
from mindmap.registry import RegistryError
from mindmap.tasks import get_task
from mindmap.tasks.check_memory import check_memory, expert_success


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed-offset", type=int, default=0)
    parser.add_argument("--decisive", default="transport", help="comma-separated decisive phase labels")
    parser.add_argument("--min-pixels", type=int, default=4)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--out", default="results/memory_check")
    parser.add_argument("--success-only", action="store_true", help="only the expert success rate (no rendering)")
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    try:
        get_task(args.task)
    except RegistryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.success_only:
        s = expert_success(args.task, args.episodes, args.seed_offset, args.out)
        print(f"{args.task}: expert success {100 * s['success']:.1f} % over {args.episodes} seeds; {s['outcomes']}")
        return 0
    s = check_memory(args.task, args.episodes, args.seed_offset, tuple(args.decisive.split(",")),
                     args.min_pixels, args.image_size, args.out)
    print(f"{args.task}: (a) cue visible before the decision in {100 * s['cue_visible_before_decision']:.1f} % "
          f"of {s['episodes']} episodes; (b) cue visible in {100 * s['decisive_frames_cue_visible_fraction']:.2f} % "
          f"of {s['decisive_frames']} decisive-phase ego frames (expert success {100 * s['expert_success']:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

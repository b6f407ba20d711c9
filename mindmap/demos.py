"""Expert demonstrations of one task: `python -m mindmap.demos --task T --num N --out DIR [--seed-offset S]`.

A rerun resumes (finished seeds are not redone); see mindmap.stages.demos.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mindmap.cli import add_config_arguments, entry_point, load_imports
from mindmap.stages.demos import generate_demos
from mindmap.variants import build_config


@entry_point
def main(argv: list[str] | None = None) -> int:

    parser = argparse.ArgumentParser(prog="python -m mindmap.demos", description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--num", type=int, default=None, help="successful demos (default task.num_demos)")
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--seed-offset", type=int, default=None, help="first seed (task.demo_seed_offset)")
    parser.add_argument("--record", type=Path, metavar="DIR",
                        help="also write each demo to DIR as a rerun recording (.rrd; needs the viz extra)")
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    load_imports(args)
    overrides = list(args.overrides)
    if args.seed_offset is not None:
        overrides.append(f"task.demo_seed_offset={args.seed_offset}")
    if args.num is not None:  # checked with the config's ranges
        overrides.append(f"task.num_demos={args.num}")
    cfg = build_config(task=args.task, preset=args.preset, overrides=overrides)
    if args.record:
        from mindmap.report.recording import import_rerun
        import_rerun()  # a missing extra is an error before any demo is made
    start = time.time()
    paths = generate_demos(cfg, args.out)
    minutes = (time.time() - start) / 60
    print(f"{len(paths)} demos of {cfg.task.name} in {args.out} ({minutes:.1f} min)")
    if args.record:
        from mindmap.report.recorders import record_demo
        for path in paths:
            print(f"wrote {record_demo(path, args.record, lambda task: cfg)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

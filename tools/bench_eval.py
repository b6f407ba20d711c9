"""Per-episode wall time of a closed-loop evaluation, serial against --workers simulator processes with batched
decisions, measured in one run on the same episodes (development-split seeds: a benchmark touches no test episode).

    .venv/bin/python tools/bench_eval.py [--checkpoint pretrained/mug_in_drawer-mindmap-s0] [--episodes 16]
                                         [--workers 2] [--device cpu] [--out results/bench_eval]

Prints per-episode seconds (evaluation wall time / episodes) of both, their ratio, and the successes of both (the
same seeds: they agree but for the float sums of a batch). Writes <out>/bench_eval.csv and <out>/COMMAND.txt.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from mindmap.pipeline import loaded_commit
from mindmap.stages.evaluate import checkpoint_config, evaluate


def timed(cfg, checkpoint: Path, episodes: int) -> tuple[float, int]:
    start = time.perf_counter()
    results = evaluate(cfg, "policy", checkpoint, episodes=episodes, progress=False)
    return (time.perf_counter() - start) / episodes, sum(r.success for r in results)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=Path("pretrained/mug_in_drawer-mindmap-s0"))
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, default=Path("results/bench_eval"))
    args = parser.parse_args(argv)
    cfg = checkpoint_config(args.checkpoint, ["eval.split=dev", f"runtime.device={args.device}"])
    rows = []
    for workers in (1, args.workers):
        per_episode, successes = timed(replace(cfg, runtime=replace(cfg.runtime, eval_workers=workers)),
                                       args.checkpoint, args.episodes)
        rows.append(dict(eval_workers=workers, episodes=args.episodes, s_per_episode=round(per_episode, 2),
                         successes=successes))
        print(f"eval_workers={workers}: {per_episode:.1f} s per episode, {successes}/{args.episodes} successes",
              flush=True)
    ratio = rows[0]["s_per_episode"] / rows[1]["s_per_episode"]
    print(f"ratio serial / {args.workers} workers: {ratio:.2f}x ({os.cpu_count()} cores)")
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "bench_eval.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]) + ["ratio"])
        writer.writeheader()
        writer.writerows([dict(r, ratio=round(ratio, 2) if r is rows[1] else 1.0) for r in rows])
    (args.out / "COMMAND.txt").write_text(
        f"{' '.join(['.venv/bin/python', 'tools/bench_eval.py'] + (argv or sys.argv[1:]))}\n"
        f"commit {loaded_commit()}, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

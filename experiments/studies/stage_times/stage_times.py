"""Wall time of every finished stage in a sweep cache, as a markdown table (for the README's speed section).

    python experiments/studies/stage_times/stage_times.py --cache runs --out /tmp/stage_times.md   # rows then go into results/stage_times/stage_times.md

Reads <cache>/demos/*/DONE.json, <cache>/dataset/*/meta.json, <cache>/train/*/DONE.json and
<cache>/eval/*/DONE.json. Demos and datasets are shared by every variant that uses them, so they are
listed once each; per-episode and per-iteration figures make runs of different sizes comparable.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.config_io import load_config


def _rows(cache: Path):
    for path in sorted(cache.glob("demos/*/DONE.json")):
        n = len(list(path.parent.glob("*.h5")))
        wall = json.loads(path.read_text())["wall_s"]
        yield "demos", path.parent.name, wall, f"{n} demos, {60 * n / wall:.1f} demos/min"
    for path in sorted(cache.glob("dataset/*/meta.json")):
        meta = json.loads(path.read_text())
        t = meta["timings_s"]
        yield ("dataset", path.parent.name, meta["wall_s"],
               f"{meta['frames']} frames at {meta['frames_per_s']:.1f}/s; extract {t['extract']:.0f} s, "
               f"integrate {t['integrate']:.0f} s, vertices {t['vertices']:.0f} s")
    for path in sorted(cache.glob("train/*/DONE.json")):
        done = json.loads(path.read_text())
        iters = load_config(path.parent).train.iterations
        yield "train", path.parent.name, done["wall_s"], f"{iters} iterations, {done['wall_s'] / iters:.2f} s/iteration"
    for path in sorted(cache.glob("eval/*/DONE.json")):
        done = json.loads(path.read_text())
        n = max(done["episodes"], 1)
        yield ("eval", path.parent.name, done["wall_s"],
               f"{done['successes']}/{done['episodes']} successes, {done['wall_s'] / n:.1f} s/episode; failures "
               + (", ".join(f"{k} {v}" for k, v in done.get("failures", {}).items()) or "none"))


def table(cache: Path) -> str:
    lines = ["| stage | directory | wall time | detail |", "|---|---|---|---|"]
    for stage, name, wall, detail in _rows(cache):
        lines.append(f"| {stage} | `{name}` | {wall / 60:.1f} min | {detail} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cache", type=Path, default=Path("runs"))
    parser.add_argument("--out", type=Path, help="markdown file to write (default: print)")
    args = parser.parse_args(argv)
    if not args.cache.is_dir():
        print(f"--cache {args.cache}: not a directory", file=sys.stderr)
        return 2
    text = table(args.cache)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

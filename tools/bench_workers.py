"""Wall time of a per-episode stage with one worker process against several, and whether both made the same files.

    .venv/bin/python tools/bench_workers.py demos mug_in_drawer [--episodes 6] [--workers 2]
    .venv/bin/python tools/bench_workers.py dataset runs/demos/mug_in_drawer-8d583f4cff96 [--episodes 6] [--workers 2]

demos: the cpu preset's expert demos for a task, seeds from 0. dataset: the first K demos of a finished demos
stage, with the config they were recorded with; the PCA is fitted once and given to both builds, so only the
per-episode work is timed. Run it on idle cores: with the cores already busy, more workers cannot help.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from mindmap.config_io import from_json
from mindmap.data.dataset import load_meta
from mindmap.data.demo_file import episode_differences, list_episodes, read_episode
from mindmap.stages.dataset import build_dataset
from mindmap.stages.demos import generate_demos
from mindmap.variants import build_config


def same_demos(a: Path, b: Path) -> bool:
    pairs = list(zip(list_episodes(a), list_episodes(b)))
    return len(pairs) == len(list_episodes(a)) == len(list_episodes(b)) and all(
        p.name == q.name and not episode_differences(read_episode(p), read_episode(q)) for p, q in pairs)


def same_datasets(a: Path, b: Path) -> bool:
    files = sorted(p.name for p in a.glob("episode_*.npz"))
    return files == sorted(p.name for p in b.glob("episode_*.npz")) and all(
        all(np.array_equal(np.load(a / f)[k], np.load(b / f)[k]) for k in np.load(a / f).files) for f in files)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stage", choices=("demos", "dataset"))
    parser.add_argument("source", help="demos: a task name; dataset: a finished demos stage directory")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    print(f"{args.stage} {args.source}: {args.episodes} episodes, load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp, walls, outs = Path(tmp), {}, {}
        if args.stage == "dataset":
            demos = Path(args.source)
            cfg = from_json((demos / "config.json").read_text())
            (tmp / "demos").mkdir()
            for path in list_episodes(demos)[:args.episodes]:
                (tmp / "demos" / path.name).symlink_to(path.resolve())
        else:
            cfg = build_config(args.source, preset="cpu")
        for workers in (1, args.workers):
            if args.stage == "demos":
                outs[workers], start = tmp / f"w{workers}", time.perf_counter()
                generate_demos(cfg, outs[workers], num=args.episodes, progress=False, workers=workers)
                walls[workers] = time.perf_counter() - start
            else:
                if 1 in outs and (outs[1] / "pca.npz").is_file():  # the second build reuses the first one's PCA
                    (tmp / f"w{workers}.partial").mkdir()
                    shutil.copy(outs[1] / "pca.npz", tmp / f"w{workers}.partial" / "pca.npz")
                outs[workers] = build_dataset(cfg, tmp / "demos", tmp / f"w{workers}", progress=False, workers=workers)
                walls[workers] = load_meta(outs[workers])["wall_s"]  # the episodes, not the PCA fit
            print(f"workers {workers}: {walls[workers]:6.1f} s, load average {os.getloadavg()[0]:.1f}", flush=True)
        same = (same_demos if args.stage == "demos" else same_datasets)(outs[1], outs[args.workers])
        print(f"speed-up {walls[1] / walls[args.workers]:.2f}x with {args.workers} workers; "
              f"{'identical' if same else 'DIFFERENT'} outputs")


if __name__ == "__main__":
    main()

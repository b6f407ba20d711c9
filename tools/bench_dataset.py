"""Dataset build wall time with one worker process against several, on the first K demos of a demos stage.

    .venv/bin/python tools/bench_dataset.py runs/demos/mug_in_drawer-8d583f4cff96 [--episodes 6] [--workers 2]

Uses the config the demos were recorded with (its dataset fields: the cpu preset's, for a sweep's demos). The PCA
is fitted once on those demos and given to both builds, so only the per-episode work is timed; the two builds
must also write the same samples, which this checks.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from mindmap.config import from_json
from mindmap.data.builder import build_dataset, load_meta
from mindmap.data.demo_file import list_episodes


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demos", type=Path, help="a finished demos stage directory (holds config.json)")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    cfg = from_json((args.demos / "config.json").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "demos").mkdir()
        for path in list_episodes(args.demos)[:args.episodes]:
            (tmp / "demos" / path.name).symlink_to(path.resolve())
        print(f"{cfg.task.name}: {args.episodes} demos, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        walls, dirs = {}, {}
        for workers in (1, args.workers):
            partial = tmp / f"w{workers}.partial"
            if (dirs.get(1, tmp) / "pca.npz").is_file():  # the second build reuses the first one's PCA
                partial.mkdir()
                shutil.copy(dirs[1] / "pca.npz", partial / "pca.npz")
            dirs[workers] = build_dataset(cfg, tmp / "demos", tmp / f"w{workers}", progress=False, workers=workers)
            meta = load_meta(dirs[workers])
            walls[workers] = meta["wall_s"]
            print(f"workers {workers}: {meta['wall_s']:6.1f} s for {meta['frames']} frames "
                  f"({meta['frames_per_s']:.1f} frames/s), load average {os.getloadavg()[0]:.1f}", flush=True)
        same = all(np.array_equal(np.load(p)[k], np.load(dirs[args.workers] / p.name)[k])
                   for p in sorted(dirs[1].glob("episode_*.npz")) for k in np.load(p).files)
        print(f"speed-up {walls[1] / walls[args.workers]:.2f}x with {args.workers} workers; samples "
              f"{'identical' if same else 'DIFFERENT'}")


if __name__ == "__main__":
    main()

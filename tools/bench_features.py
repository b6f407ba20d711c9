"""Throughput (images/s) of the feature extractors on 128x128 uint8 frames (the task camera size).

    .venv/bin/python tools/bench_features.py [--sizes 126 168 224] [--batches 1 16] [--images 32]

Times `extract` end to end (resize + normalise + forward + copy out) after one warm-up call;
CPU threads = torch default unless --threads is given. Prints wall-clock images/s and process CPU
ms per image (with --threads 1 the latter barely depends on other jobs sharing the cores).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from mindmap.config import FeaturesConfig
from mindmap.features import make_extractor


def measure(extractor, frames: np.ndarray, batch: int) -> tuple[float, float]:
    """(wall images/s, process CPU ms per image); CPU time is less sensitive to other jobs."""
    extractor.extract(frames[:batch])  # warm-up: position-table cache, allocator, kernels
    wall, cpu = time.perf_counter(), time.process_time()
    extractor.extract(frames)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return len(frames) / wall, 1000 * cpu / len(frames)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[126, 168, 224])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--images", type=int, default=32, help="frames timed per setting")
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    frames = np.random.default_rng(0).integers(0, 256, (args.images, 128, 128, 3), dtype=np.uint8)
    # the load average tells whether other processes shared the cores during the run
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.images} frames of 128x128, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name in ("dinov2_vits14", "rgb"):
        for size in args.sizes:
            for batch in args.batches:
                ext = make_extractor(FeaturesConfig(extractor=name, input_size=size, batch_size=batch))
                rate, cpu_ms = measure(ext, frames, batch)
                load = os.getloadavg()[0]
                print(f"{name:14s} input {size:3d} ({size // 14:2d}x{size // 14:<2d}) batch {batch:2d}: "
                      f"{rate:8.1f} images/s ({1000 / rate:6.1f} ms/image, {cpu_ms:6.1f} CPU ms/image), load {load:.1f}")


if __name__ == "__main__":
    main()

"""Dataset CLI: build (or reuse) the per-timestamp training samples of a task.

    python -m mindmap.dataset --task cube_stacking --demos runs/demos/<dir> --preset cpu
    python -m mindmap.dataset --task cube_stacking --preset smoke --set features.extractor=rgb

Without --demos the demos stage runs (or is reused) first. The output directory defaults to
<cache>/dataset/<task>-<hash of the dataset fields>.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mindmap import pipeline
from mindmap.cli import add_config_arguments, add_runtime_arguments, entry_point, load_imports
from mindmap.data.dataset import load_meta
from mindmap.stages.dataset import build_dataset
from mindmap.variants import build_config


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.dataset", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True)
    parser.add_argument("--variant", default="mindmap", help="variant whose data settings to use")
    parser.add_argument("--demos", type=Path, help="directory of demonstration files (default: demos stage)")
    parser.add_argument("--out", type=Path, help="dataset directory (default: under --cache)")
    parser.add_argument("--cache", type=Path, default=Path("runs"))
    add_config_arguments(parser)
    add_runtime_arguments(parser, training=False, evaluation=False)
    args = parser.parse_args(argv)
    load_imports(args)
    cfg = build_config(task=args.task, variant=args.variant, preset=args.preset, overrides=args.overrides)
    demos = args.demos or pipeline.demos_stage(cfg, args.cache)
    out = build_dataset(cfg, demos, args.out or pipeline.stage_dir(cfg, args.cache, "dataset"))
    meta = load_meta(out)
    print(json.dumps({k: meta[k] for k in ("num_samples", "bytes_per_sample", "frames_per_s", "timings_s")}))
    print(f"dataset: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

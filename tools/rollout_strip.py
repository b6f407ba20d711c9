"""Rollout strips: the ego view at each decision of a closed-loop episode, with the keypose the policy
chose projected into it (green: gripper to close, red: to open), for one success and one failure.

    python tools/rollout_strip.py --checkpoint runs/train/<dir> --out results/rollouts/mug_in_drawer.png

Seeds eval.seed_offset + i are tried in order (at most --tries) until one success and one failure are
found; a row is drawn for each found. A keypose behind the camera or outside the image is not drawn.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mindmap.atomic import save_figure  # noqa: E402
from mindmap.cli import entry_point  # noqa: E402
from mindmap.config import ConfigError  # noqa: E402
from mindmap.evaluate import run_episode  # noqa: E402
from visualize_attention import load_actor  # noqa: E402


def project(frame, point) -> tuple[float, float] | None:
    """World point (3,) -> image (u, v) pixels of `frame` (OpenCV camera), None if behind the camera."""
    cam = np.linalg.inv(frame.cam_to_world) @ np.append(point, 1.0)
    if cam[2] <= 0:
        return None
    uvw = frame.intrinsics @ cam[:3]
    return uvw[0] / uvw[2] - 0.5, uvw[1] / uvw[2] - 0.5


def draw(rows: list, path: Path, title: str, max_cols: int = 14) -> None:
    cols = min(max(len(d) for _, d in rows), max_cols)
    fig, axes = plt.subplots(len(rows), cols, figsize=(max(1.6 * cols, 8), 1.9 * len(rows)), squeeze=False)
    for r, (label, decisions) in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(decisions):
                continue
            d = decisions[c]
            ax.imshow(d["rgb"])
            uv = project(d["frame"], d["keypose"].pos[0])
            size = d["rgb"].shape[0]
            if uv is not None and 0 <= uv[0] < size and 0 <= uv[1] < size:
                ax.plot(*uv, "o", ms=7, mfc="none", mew=2, color="lime" if d["keypose"].closedness[0] > 0.5 else "red")
            ax.set_title(f"step {d['step']}", fontsize=7)
        axes[r, 0].text(-0.1, 0.5, label, transform=axes[r, 0].transAxes, rotation=90, ha="right", va="center", fontsize=8)
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path, dpi=100)


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--tries", type=int, default=10)
    parser.add_argument("--columns", type=int, default=14, help="decisions drawn per row, the first ones (default 14)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="eval or sampler override, e.g. --set eval.max_steps=300")
    args = parser.parse_args(argv)
    if args.columns < 1:
        raise ConfigError(f"--columns {args.columns}: expected at least 1 decision per row")
    cfg, env, actor = load_actor(args.checkpoint, args.overrides, probe=False)
    found: dict[bool, tuple] = {}
    try:
        for i in range(args.tries):
            seed = cfg.eval.seed_offset + i
            actor.decisions = []
            result = run_episode(env, actor, seed, cfg)
            if result.success not in found:
                reason = "success" if result.success else result.failure_reason
                found[result.success] = (f"seed {seed}: {reason}", list(actor.decisions))
                print(f"seed {seed}: {reason}, {result.decisions} decisions, {result.steps} steps")
            if len(found) == 2:
                break
    finally:
        env.close()
    rows = [found[k] for k in (True, False) if k in found]
    draw(rows, args.out, f"{cfg.task.name} {cfg.variant}: ego view at each decision, circle = chosen keypose",
         max_cols=args.columns)
    print(f"wrote {args.out} ({', '.join(label for label, _ in rows)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

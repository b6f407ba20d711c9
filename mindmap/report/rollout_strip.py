"""Rollout strips: the ego view at each decision of a closed-loop episode, with the keypose the policy chose
projected into it (green circle: gripper to close, red: to open). Frames are OpenCV cameras (x right, y down,
z forward), `cam_to_world` camera -> world, world metres."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mindmap.report.plots import save_figure


def project(frame, point) -> tuple[float, float] | None:
    """World point (3,) -> image (u, v) pixels of `frame` (OpenCV camera), None if behind the camera."""
    cam = np.linalg.inv(frame.cam_to_world) @ np.append(point, 1.0)
    if cam[2] <= 0:
        return None
    uvw = frame.intrinsics @ cam[:3]
    return uvw[0] / uvw[2] - 0.5, uvw[1] / uvw[2] - 0.5


def draw(rows: list, path: Path, title: str, max_cols: int = 14) -> Path:
    """One row per (label, decisions) of at most `max_cols` decisions each, written as a PNG to `path`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    return save_figure(fig, path, dpi=100)

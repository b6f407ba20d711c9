"""Top-down picture of one demo's featurized reconstruction: fused RGB beside the feature PCA
(the paper's appendix figure), with the last ego frame inset.

    python tools/render_reconstruction.py --task mug_in_drawer --preset cpu --out docs/images
    python tools/render_reconstruction.py --demo runs/demos/<dir>/episode_0000000.h5 --task mug_in_drawer
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mindmap.data.demo_file import read_episode  # noqa: E402
from mindmap.data.tokens import TokenBuilder  # noqa: E402
from mindmap.reconstruction.export import pca_colors  # noqa: E402
from mindmap.report.plots import save_figure  # noqa: E402
from mindmap.tasks import get_task  # noqa: E402
from mindmap.variants import build_config  # noqa: E402


def reconstruct(cfg, episode):
    """Integrate every ego frame of `episode` (full VFM features, no PCA); return verts, feats, rgb."""
    builder = TokenBuilder(cfg, get_task(cfg.task.name))
    feats = builder.features(episode.ego.rgb)
    for t in range(len(episode.ego.rgb)):
        e = episode.ego
        builder.integrate(e.rgb[t], e.depth[t], e.intrinsics[t], e.cam_to_world[t], e.robot_mask[t], feats[t])
    return builder.recon.featurized_vertices(with_rgb=True)


def plot(verts, feats, rgb, ego_rgb, title: str, path: Path) -> None:
    order = np.argsort(verts[:, 2])  # draw higher points last: a top-down view
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), gridspec_kw={"width_ratios": [1, 1, 0.7]})
    for ax, colours, name in ((axes[0], rgb, "fused RGB"), (axes[1], pca_colors(feats), "feature PCA (3 components)")):
        ax.scatter(verts[order, 0], verts[order, 1], c=colours[order], s=2, linewidths=0)
        ax.set_aspect("equal"), ax.set_title(name), ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)")
    axes[2].imshow(ego_rgb), axes[2].set_title("last ego frame"), axes[2].axis("off")
    fig.suptitle(title)
    save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True)
    parser.add_argument("--demo", type=Path, help="a demo file (default: record one expert episode now)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    args = parser.parse_args(argv)
    cfg = build_config(args.task, preset=args.preset, overrides=["features.dim=0", *args.overrides])
    demo = args.demo
    if demo is None:
        from mindmap.stages.demos import generate_demos
        demo = generate_demos(cfg, Path(tempfile.mkdtemp()), num=1)[0]
    episode = read_episode(demo)
    verts, feats, rgb = reconstruct(cfg, episode)
    path = args.out / f"{args.task}_reconstruction.png"
    plot(verts, feats, rgb, episode.ego.rgb[-1],
         f"{args.task}: {len(verts)} featurized vertices, {cfg.features.extractor} features", path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How much a map voxel's feature changes between decision frames, overwriting against EMA blending.

    python tools/feature_stability.py --demos runs/demos/mug_in_drawer-XXXX --pca runs/dataset/mug_in_drawer-YYYY/pca.npz \
        --episodes 3 --out results/feature_stability/mug_in_drawer.md

Replays each demo through two FeatureTSDFs that differ only in reconstruction.blend_alpha (1.0: the latest
observation, `mindmap`; the `feature_blending` variant's alpha), with the same DINOv2 + PCA features and robot
masks as the dataset builder. Probe points are the featurized mesh vertices of the overwriting map at the last
frame (world metres). At each decision frame (a keypose reached) after the first, every probe whose nearest
feature voxel exists at both frames gives a relative change |f_k - f_(k-1)| / mean(|f_k|, |f_(k-1)|).
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_text
from mindmap.data.demo_file import list_episodes, read_episode
from mindmap.data.tokens import TokenBuilder
from mindmap.features.pca import PCA
from mindmap.reproducible import reproducible_numerics
from mindmap.sim import get_task
from mindmap.variants import build_config


def _integrate(builder: TokenBuilder, ep, feats, t: int) -> None:
    builder.integrate(ep.ego.rgb[t], ep.ego.depth[t], ep.ego.intrinsics[t], ep.ego.cam_to_world[t],
                      ep.ego.robot_mask[t], feats[t])


def _probe_features(builder: TokenBuilder, probes: np.ndarray) -> np.ndarray:
    """(n, F) features of each probe's nearest feature voxel, NaN where none is observed yet."""
    grid = builder.recon._grid  # noqa: SLF001  the map's own lookup, as featurized_vertices uses it
    rows = grid.nearest(probes)
    out = np.full((len(probes), grid.feature_dim), np.nan, np.float32)
    out[rows >= 0] = grid.features(rows[rows >= 0])
    return out


def decision_changes(builders: dict[str, TokenBuilder], ep, num_probes: int, rng) -> dict[str, np.ndarray]:
    """Relative feature change of the probes between consecutive decision frames, per rule (flat arrays)."""
    first = next(iter(builders.values()))
    feats = first.features(ep.ego.rgb)  # both rules read the same features
    first.reset()
    for t in range(len(ep.ego.rgb)):  # pass 1: where the final map has surface
        _integrate(first, ep, feats, t)
    verts, _ = first.recon.featurized_vertices()
    probes = verts[rng.choice(len(verts), min(num_probes, len(verts)), replace=False)]
    decisions, changes = set(ep.reached_frame.tolist()), {}
    for name, builder in builders.items():  # pass 2: the probes' features at every decision frame
        builder.reset()
        snapshots = []
        for t in range(len(ep.ego.rgb)):
            _integrate(builder, ep, feats, t)
            if t in decisions:
                snapshots.append(_probe_features(builder, probes))
        deltas = []
        for before, after in zip(snapshots, snapshots[1:]):
            both = ~np.isnan(before[:, 0]) & ~np.isnan(after[:, 0])
            scale = 0.5 * (np.linalg.norm(before[both], axis=1) + np.linalg.norm(after[both], axis=1))
            deltas.append(np.linalg.norm(after[both] - before[both], axis=1) / np.maximum(scale, 1e-6))
        changes[name] = np.concatenate(deltas) if deltas else np.zeros(0)
    return changes


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=Path, required=True, help="a finished demos stage directory")
    parser.add_argument("--pca", type=Path, required=True, help="the dataset's pca.npz (the map's feature reduction)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--probes", type=int, default=2000)
    parser.add_argument("--out", type=Path, help="markdown file to write (default: print only)")
    args = parser.parse_args(argv)
    reproducible_numerics()
    paths = list_episodes(args.demos)[:args.episodes]
    task = read_episode(paths[0]).task
    base = build_config(task, "mindmap", 0, preset="cpu")
    alpha = build_config(task, "feature_blending", 0, preset="cpu").reconstruction.blend_alpha
    pca = PCA.load(args.pca)
    first = TokenBuilder(base, get_task(task), pca)
    blended = replace(base, reconstruction=replace(base.reconstruction, blend_alpha=alpha))
    builders = {"overwrite (alpha 1.0)": first,
                f"EMA (alpha {alpha})": TokenBuilder(blended, first.spec, pca, first.extractor)}
    pooled = {name: [] for name in builders}
    for i, path in enumerate(paths):
        for name, values in decision_changes(builders, read_episode(path), args.probes,
                                             np.random.default_rng(i)).items():
            pooled[name].append(values)
    lines = [f"Feature change of map voxels between consecutive decision frames, {task}, {len(paths)} demos of "
             f"`{args.demos}`, {args.probes} probe points per demo (`tools/feature_stability.py`).", "",
             "| rule | probe-decision pairs | changed | median change of the changed | mean of the changed | p90 |",
             "|---|---|---|---|---|---|"]
    for name, parts in pooled.items():
        v = np.concatenate(parts)
        moved = v[v > 0]  # a voxel out of view between two decisions keeps its feature under either rule
        lines.append(f"| {name} | {len(v)} | {len(moved) / max(len(v), 1):.0%} | {np.median(moved):.3f} | "
                     f"{moved.mean():.3f} | {np.quantile(moved, 0.9):.3f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()

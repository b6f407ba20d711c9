"""How much a map voxel's feature changes between decision frames, overwriting against EMA blending.

    python experiments/studies/feature_stability/feature_stability.py --demos runs/demos/mug_in_drawer-XXXX \
        --pca runs/dataset/mug_in_drawer-YYYY/pca.npz --episodes 5 --out results/feature_stability/mug_in_drawer.md

Replays each demo through two FeatureTSDFs that differ only in reconstruction.blend_alpha (1.0: the latest
observation, `mindmap`; the `feature_blending` variant's alpha), with the same DINOv2 + PCA features and robot
masks as the dataset builder. Probe points (world metres) are featurized mesh vertices of the overwriting map: the
whole map at the last frame, and the map in a column under the grasp and under the place keypose when each was
reached (the decisions up to then are the ones that aim the hand there). At each decision frame (a keypose
reached) after the first, every probe whose nearest feature voxel exists at both frames gives a relative change
|f_k - f_(k-1)| / mean(|f_k|, |f_(k-1)|); a reference row gives the same measure between two different voxels.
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
from mindmap.tasks import get_task
from mindmap.variants import build_config

REFERENCE = "reference: two different voxels"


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


def probe_regions(ep, num_probes: int, builder: TokenBuilder, feats, rng, radius: float) -> dict[str, tuple]:
    """Probe points per region, (probes (n,3) world metres, last decision frame counted): the whole final map, and
    the map under the last `grasp` and the last `place` keypose (end effector 0; a vertical column of `radius`,
    since what the hand is aimed at lies below it) as it stood when that keypose was reached."""
    wanted = {"whole map": (len(ep.ego.rgb) - 1, None)}
    for phase in ("grasp", "place"):
        if phase in ep.kp_phase:
            k = len(ep.kp_phase) - 1 - ep.kp_phase[::-1].index(phase)
            wanted[f"under the {phase}, {radius * 100:.0f} cm"] = (int(ep.reached_frame[k]), ep.kp_pos[k, 0])
    builder.reset()
    out = {}
    for t in range(len(ep.ego.rgb)):
        _integrate(builder, ep, feats, t)
        for name, (frame, centre) in wanted.items():
            if frame != t:
                continue
            verts, _ = builder.recon.featurized_vertices()
            if centre is not None:
                verts = verts[np.linalg.norm(verts[:, :2] - centre[:2], axis=1) < radius]
            out[name] = (verts[rng.choice(len(verts), min(num_probes, len(verts)), replace=False)], frame)
    return out


def _relative_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| / mean(|a|, |b|) per row, over the rows where both features exist."""
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    scale = 0.5 * (np.linalg.norm(a[both], axis=1) + np.linalg.norm(b[both], axis=1))
    return np.linalg.norm(a[both] - b[both], axis=1) / np.maximum(scale, 1e-6)


def decision_changes(builders: dict[str, TokenBuilder], ep, num_probes: int, rng,
                     radius: float = 0.06) -> dict[str, dict[str, np.ndarray]]:
    """Relative feature change of the probes between consecutive decision frames: region -> rule -> flat array.
    A region counts the decision pairs that end at or before its frame (the grasp region: the approach to it).
    REFERENCE is the same measure between two different probes of the region in the first rule's map, at the
    later frame of each pair: how far apart unrelated voxels' features are."""
    first_rule = next(iter(builders))
    first = builders[first_rule]
    feats = first.features(ep.ego.rgb)  # both rules read the same features
    regions = probe_regions(ep, num_probes, first, feats, rng, radius)
    probes = np.concatenate([p for p, _ in regions.values()])
    decisions = sorted(set(ep.reached_frame.tolist()))
    snapshots = {}
    for name, builder in builders.items():  # the probes' features at every decision frame
        builder.reset()
        snapshots[name] = []
        for t in range(len(ep.ego.rgb)):
            _integrate(builder, ep, feats, t)
            if t in decisions:
                snapshots[name].append(_probe_features(builder, probes))
    changes, start = {}, 0
    for region, (points, last_frame) in regions.items():
        rows = slice(start, start + len(points))
        start += len(points)
        changes[region] = {}
        pairs = [j for j in range(len(decisions) - 1) if decisions[j + 1] <= last_frame]
        for name, snaps in snapshots.items():
            deltas = [_relative_change(snaps[j + 1][rows], snaps[j][rows]) for j in pairs]
            changes[region][name] = np.concatenate(deltas) if deltas else np.zeros(0)
        other = np.roll(np.arange(len(points)), 1)  # the probes are a random sample, so a neighbour is any other
        reference = snapshots[first_rule]
        deltas = [_relative_change(reference[j + 1][rows], reference[j + 1][rows][other]) for j in pairs]
        changes[region][REFERENCE] = np.concatenate(deltas) if deltas else np.zeros(0)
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
    pooled = {}
    for i, path in enumerate(paths):
        for region, per_rule in decision_changes(builders, read_episode(path), args.probes,
                                                 np.random.default_rng(i)).items():
            for name, values in per_rule.items():
                pooled.setdefault((region, name), []).append(values)
    lines = [f"Feature change of map voxels between consecutive decision frames, {task}, {len(paths)} demos of "
             f"`{args.demos}`, {args.probes} probe points per demo (`experiments/studies/feature_stability/feature_stability.py`).", "",
             "| probes | rule | probe-decision pairs | changed | median change of the changed | mean of the changed "
             "| p90 |", "|---|---|---|---|---|---|---|"]
    for (region, name), parts in pooled.items():
        v = np.concatenate(parts)
        moved = v[v > 0]  # a voxel out of view between two decisions keeps its feature under either rule
        if len(moved) == 0:
            lines.append(f"| {region} | {name} | {len(v)} | 0% | - | - | - |")
            continue
        lines.append(f"| {region} | {name} | {len(v)} | {len(moved) / len(v):.0%} | {np.median(moved):.3f} | "
                     f"{moved.mean():.3f} | {np.quantile(moved, 0.9):.3f} |")
    lines += ["", "Changed: the share of pairs whose feature differs (a voxel out of view between two decisions keeps "
              "it); for the reference, the share of probe pairs on two different voxels (mesh vertices can share one). "
              "The grasp and place probes are taken from the map when that keypose was reached, in a vertical "
              "column around it, and count the decision pairs up to then."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()

"""Do the cpu preset's ego features tell the cubes apart? At the expert's look pose (its first keypose), the ego
frame's feature patch that each cube covers most is collected over N evaluation seeds, and a leave-one-out
nearest-centroid classifier names the colour from (a) the raw DINOv2 ViT-S/14 channels (384), (b) the task's PCA
projection that the policy reads (features.dim of the dataset, 64 at the cpu preset) and (c) the patch mean colour
(the `rgb` extractor, the no_vfm input). Each channel is standardised over the patches first, so no
channel weighs in the distance by its scale alone.

    .venv/bin/python experiments/studies/cube_check/colour_probe.py runs/dataset/cube_stacking-<hash> N 2>/dev/null | grep -v gym \
        > results/cube_check/colour_probe.md      # robosuite's import prints a gym warning on stdout

Grid: the dataset's features.input_size / 14 patches a side (9 x 9 at the cpu preset, 126 px from the 128 px frame),
patch (i, j) covering image rows and columns [i, i + 1) x frame size / grid, edges floored as for the
tokens' robot cells (mindmap.data.tokens.cell_share). A cube counts when it covers at least
MIN_COVER of some patch; the table also gives how much of its best patch a cube covers.
"""
import sys
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from mindmap.config_io import load_config
from mindmap.data.tokens import cell_share
from mindmap.features import make_extractor
from mindmap.features.pca import PCA
from mindmap.tasks.arm.cube_stacking import ORDER, make_env, make_expert
from mindmap.tasks.executor import execute_keypose
from mindmap.tasks.rendering import geoms_of_bodies, render_camera

MIN_COVER = 0.15


def loo_predictions(x: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Leave-one-out nearest-centroid colour of each standardised row of x."""
    x = (x - x.mean(0)) / (x.std(0) + 1e-8)
    predicted = []
    for k in range(len(x)):
        keep = np.arange(len(x)) != k
        centroids = {c: x[keep & (labels == c)].mean(0) for c in ORDER if (keep & (labels == c)).any()}
        predicted.append(min(centroids, key=lambda c: np.linalg.norm(x[k] - centroids[c])))
    return np.array(predicted)


dataset, episodes = Path(sys.argv[1]), int(sys.argv[2])
cfg = load_config(dataset)
dino = make_extractor(cfg.features)
rgb_mean = make_extractor(replace(cfg.features, extractor="rgb"))
pca = PCA.load(dataset / "pca.npz")
grid = cfg.features.input_size // 14
env = make_env(cfg.task)
samples = defaultdict(list)  # "dinov2" / "pca" / "rgb" -> feature rows; "label" -> colours
try:
    for i in range(episodes):
        env.reset(cfg.eval.seed_offset + i)
        execute_keypose(env, make_expert(env).next_keypose())  # the expert's look pose over the table
        frame = env.render_ego()
        raw, colour_feats = dino.extract(frame.rgb[None])[0], rgb_mean.extract(frame.rgb[None])[0]
        for colour in ORDER:  # this cube's pixels: its geoms rendered as the "cue" of a segmentation pass
            body = env.sim.model.body_name2id(env.cubes[colour].root_body)
            mask = render_camera(env.sim, env.ego_camera, env.image_size, env._robot_geoms,
                                 geoms_of_bodies(env.sim.model, {body})).cue_mask
            cover = cell_share(mask, grid, grid)
            samples["cover " + colour].append(cover.max())
            if cover.max() < MIN_COVER:
                continue
            r, c = np.unravel_index(cover.argmax(), cover.shape)
            samples["dinov2"].append(raw[r, c])
            samples["pca"].append(pca.transform(raw[r, c][None])[0])
            samples["rgb"].append(colour_feats[r, c])
            samples["label"].append(colour)
finally:
    env.close()
labels = np.array(samples["label"])
print(f"dataset `{dataset.name}` ({cfg.features.extractor} at {cfg.features.input_size} px, PCA to {pca.dim}), "
      f"seeds {cfg.eval.seed_offset}-{cfg.eval.seed_offset + episodes - 1} at the expert's look pose; patches per "
      f"colour (covering at least {MIN_COVER} of a patch): " + ", ".join(f"{c} {int((labels == c).sum())}" for c in ORDER)
      + "; share of its best patch a cube covers, median: "
      + ", ".join(f"{c} {np.median(samples['cover ' + c]):.2f}" for c in ORDER) + "\n")
confusions = [(a, b) for a in ORDER for b in ORDER if a != b]
print("| features | channels | leave-one-out nearest-centroid accuracy (3 colours; chance 0.33) | "
      + " | ".join(f"{a} taken for {b}" for a, b in confusions) + " |\n|---|---|---|" + "---|" * len(confusions))
for name in ("dinov2", "pca", "rgb"):
    x = np.array(samples[name], dtype=np.float64)
    predicted = loo_predictions(x, labels)
    print(f"| {name} | {x.shape[1]} | {(predicted == labels).mean():.2f} | "
          + " | ".join(str(int(((labels == a) & (predicted == b)).sum())) for a, b in confusions) + " |")

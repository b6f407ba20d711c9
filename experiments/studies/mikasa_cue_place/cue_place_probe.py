"""What a MIKASA Remember task's map holds at the cue's place when the choice is made.

    python experiments/studies/mikasa_cue_place/cue_place_probe.py <demos dir of remember_color3> 20 \
        --out results/mikasa_cue_place/remember_color3.txt

Each expert demo's ego frames are fused as the cpu preset does (1 cm voxels, latest feature wins), with RGB as the
feature so the colour is readable. The cue's place is the centroid of its back-projected pixels in the first frame
that shows it (world metres). Per frame up to the choice (the frame on which the last keypose before the first
"transport" keypose was reached): the map vertices within 3 cm of that place in x-y and over 1 cm above the table,
and the largest channel difference between their mean colour and the cue's mean pixel colour (0-1).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_text
from mindmap.data.demo_file import read_episode
from mindmap.data.tokens import TokenBuilder
from mindmap.tasks import get_task
from mindmap.tasks.check_memory import cue_in_view
from mindmap.variants import build_config

RADIUS, ABOVE = 0.03, 0.01  # metres


def cue_place(ego, t: int) -> np.ndarray:
    """World position of the cue's pixels in frame t (OpenCV camera axes, camera-to-world)."""
    v, u = np.nonzero(ego.cue_mask[t])
    z = ego.depth[t][v, u]
    K = ego.intrinsics[t]
    cam = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z, np.ones_like(z)])
    return (ego.cam_to_world[t] @ cam)[:3].mean(1)


def probe(path: Path, task: str) -> dict:
    cfg = build_config(task, preset="cpu", overrides=["features.extractor=rgb", "features.dim=0"])
    ep = read_episode(path)
    ego, builder = ep.ego, TokenBuilder(cfg, get_task(task))
    features = builder.features(ego.rgb)
    cue_frames = [t for t in range(ep.num_frames) if cue_in_view(ego.cue_mask[t])]
    choice = int(ep.reached_frame[list(ep.kp_phase).index("transport") - 1])
    place, cue_rgb = cue_place(ego, cue_frames[0]), ego.rgb[cue_frames[0]][ego.cue_mask[cue_frames[0]]].mean(0) / 255
    counts, differences = [], []
    for t in range(choice + 1):
        builder.integrate(ego.rgb[t], ego.depth[t], ego.intrinsics[t], ego.cam_to_world[t], ego.robot_mask[t],
                          features[t])
        vertices, _, rgb = builder.recon.featurized_vertices(with_rgb=True)
        near = (np.linalg.norm(vertices[:, :2] - place[:2], axis=1) < RADIUS) & (vertices[:, 2] > ABOVE)
        counts.append(int(near.sum()))
        differences.append(float(np.abs(rgb[near].mean(0) - cue_rgb).max()) if near.any() else float("nan"))
    return dict(name=path.name, cue_frames=cue_frames, choice=choice, counts=counts, differences=differences)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demos", type=Path)
    parser.add_argument("num", type=int)
    parser.add_argument("--task", default="remember_color3")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    results = [probe(p, args.task) for p in sorted(args.demos.glob("episode_*.h5"))[:args.num]]
    lines = [f"# {args.task}: the map at the cue's place, {len(results)} expert demos of {args.demos.name}",
             f"# command: python {' '.join(sys.argv)}", ""]
    for r in results:
        lines.append(f"{r['name']}: cue in frames {r['cue_frames']}, choice at frame {r['choice']}; vertices "
                     f"{r['counts']}; colour difference {[round(d, 2) for d in r['differences']]}")
    last_cue = np.array([r["counts"][r["cue_frames"][-1]] for r in results])
    at_choice = np.array([r["counts"][r["choice"]] for r in results])
    diff_cue = np.array([r["differences"][r["cue_frames"][-1]] for r in results])
    diff_choice = np.array([r["differences"][r["choice"]] for r in results])
    lines += ["", f"vertices near the cue's place: median {np.median(last_cue):.0f} in the last frame showing the cue, "
              f"{np.median(at_choice):.0f} at the choice (fewer in {int((at_choice < last_cue).sum())} of "
              f"{len(results)}, none left in {int((at_choice == 0).sum())})",
              f"their colour's largest channel difference to the cue: median {np.nanmedian(diff_cue):.2f} in the last "
              f"cue frame, {np.nanmedian(diff_choice):.2f} at the choice (larger in "
              f"{int((diff_choice > diff_cue + 0.05).sum())} of {len(results)} by more than 0.05)"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines[-2:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

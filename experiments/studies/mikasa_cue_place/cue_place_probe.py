"""What a MIKASA Remember task's map holds at the cue's place when the choice is made.

    python experiments/studies/mikasa_cue_place/cue_place_probe.py <demos dir of remember_color3> 30 \
        --blend-alpha 1.0 --out results/mikasa_cue_place/remember_color3-alpha1.0.txt

Each expert demo's ego frames are fused as the cpu preset does (1 cm voxels, latest feature wins; --blend-alpha 0.1:
feature_blending's EMA), with RGB as the feature so the colour is readable. The cue's place is the centroid of its
back-projected pixels in the first frame that shows it (world metres). Per frame up to the choice (the frame on
which the last keypose before the first "transport" keypose was reached): the map vertices within 3 cm of that place
in x-y and over 1 cm above the table, and whether their mean feature (the RGB extractor's patch colour, what the
policy reads; not the TSDF's fused colour) still says the cue's colour: its largest channel above the table's mean
feature (vertices at most 1 cm up) is the cue's largest. A 14-pixel patch mixes a 4 cm cube with the table, so the
raw colour is diluted.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_text
from mindmap.data.demo_file import read_episode
from mindmap.data.tokens import TokenBuilder
from mindmap.geometry import pixels_to_world
from mindmap.tasks import get_task
from mindmap.tasks.check_memory import cue_in_view
from mindmap.variants import build_config

RADIUS, ABOVE = 0.03, 0.01  # metres


def cue_place(ego, t: int) -> np.ndarray:
    """World position of the cue's pixels in frame t (OpenCV camera axes, camera-to-world)."""
    v, u = np.nonzero(ego.cue_mask[t])
    return pixels_to_world(u, v, ego.depth[t][v, u], ego.intrinsics[t], ego.cam_to_world[t]).mean(0)


def probe(path: Path, task: str, blend_alpha: float) -> dict:
    cfg = build_config(task, preset="cpu", overrides=["features.extractor=rgb", "features.dim=0",
                                                      f"reconstruction.blend_alpha={blend_alpha}"])
    ep = read_episode(path)
    ego, builder = ep.ego, TokenBuilder(cfg, get_task(task))
    features = builder.features(ego.rgb)
    cue_frames = [t for t in range(ep.num_frames) if cue_in_view(ego.cue_mask[t])]
    choice = int(ep.reached_frame[list(ep.kp_phase).index("transport") - 1])
    place, cue_rgb = cue_place(ego, cue_frames[0]), ego.rgb[cue_frames[0]][ego.cue_mask[cue_frames[0]]].mean(0)
    counts, says_cue = [], []
    for t in range(choice + 1):
        builder.integrate(ego.rgb[t], ego.depth[t], ego.intrinsics[t], ego.cam_to_world[t], ego.robot_mask[t],
                          features[t])
        vertices, colour = builder.recon.featurized_vertices()  # the RGB feature, as the policy reads it
        near = (np.linalg.norm(vertices[:, :2] - place[:2], axis=1) < RADIUS) & (vertices[:, 2] > ABOVE)
        counts.append(int(near.sum()))
        table = colour[vertices[:, 2] <= ABOVE].mean(0)
        says_cue.append(bool(near.any()) and int(np.argmax(colour[near].mean(0) - table)) == int(np.argmax(cue_rgb)))
    return dict(name=path.name, cue_frames=cue_frames, choice=choice, counts=counts, says_cue=says_cue)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demos", type=Path)
    parser.add_argument("num", type=int)
    parser.add_argument("--task", default="remember_color3")
    parser.add_argument("--blend-alpha", type=float, default=1.0, help="1: latest feature wins; 0.1: feature_blending")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    results = [probe(p, args.task, args.blend_alpha) for p in sorted(args.demos.glob("episode_*.h5"))[:args.num]]
    lines = [f"# {args.task}: the map at the cue's place, {len(results)} expert demos of {args.demos.name}, "
             f"reconstruction.blend_alpha={args.blend_alpha}",
             f"# command: python {' '.join(sys.argv)}", ""]
    for r in results:
        lines.append(f"{r['name']}: cue in frames {r['cue_frames']}, choice at frame {r['choice']}; vertices "
                     f"{r['counts']}; says the cue's colour {[int(x) for x in r['says_cue']]}")
    last_cue = np.array([r["counts"][r["cue_frames"][-1]] for r in results])
    at_choice = np.array([r["counts"][r["choice"]] for r in results])
    cue_said = sum(r["says_cue"][r["cue_frames"][-1]] for r in results)
    choice_said = sum(r["says_cue"][r["choice"]] for r in results)
    lines += ["", f"vertices near the cue's place: median {np.median(last_cue):.0f} in the last frame showing the cue, "
              f"{np.median(at_choice):.0f} at the choice (fewer in {int((at_choice < last_cue).sum())} of "
              f"{len(results)}, none left in {int((at_choice == 0).sum())})",
              f"their feature says the cue's colour in {cue_said} of {len(results)} demos in the last frame showing "
              f"the cue, in {choice_said} at the choice"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines[-2:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Where the policy looks (the paper's Figure 5): a top-down view of one decision's context tokens,
coloured by the first cross-attention layer's weights (action query -> context, mean over heads,
final denoising step), with the current ego view inset.

    python tools/visualize_attention.py --checkpoint runs/train/<mug_in_drawer-mindmap dir> \
        --seed 1000000 --phase transport --out results/attention/mug_in_drawer.png

The episode runs closed loop with the policy (evaluation's PolicyActor); the pictured decision is
the first one taken while the gripper holds the object (--phase transport, the decisive phase of the
memory check) or decision number --decision. Reconstruction tokens are circles, current RGB-D
tokens squares; the star is the predicted keypose, the cross the gripper now. World metres, x
forward from the robot, y left.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mindmap.report.decisions import context_tokens, load_actor  # noqa: E402
from mindmap.report.plots import save_figure  # noqa: E402
from mindmap.stages.evaluate import run_episode  # noqa: E402


def in_view(frame, xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: world points (N,3) in front of the ego camera and inside its image (OpenCV pinhole)."""
    cam = (np.linalg.inv(frame.cam_to_world) @ np.c_[xyz, np.ones(len(xyz))].T)[:3].T
    z = np.where(cam[:, 2] > 1e-6, cam[:, 2], np.nan)
    u = frame.intrinsics[0, 0] * cam[:, 0] / z + frame.intrinsics[0, 2]
    v = frame.intrinsics[1, 1] * cam[:, 1] / z + frame.intrinsics[1, 2]
    h, w = frame.depth.shape
    with np.errstate(invalid="ignore"):
        return (u >= 0) & (u < w) & (v >= 0) & (v < h)


def attention_split(cfg, record: dict, workspace) -> dict:
    """Shares of the first cross-attention's weight on current-view tokens, reconstruction tokens in the
    current view, and reconstruction tokens out of it (what only the memory can supply)."""
    xyz, names, mask = context_tokens(cfg, record["batch"], workspace)
    w = np.where(mask, record["weights"], 0.0)
    mesh, visible = names == "mesh", in_view(record["frame"], xyz)
    total = w.sum()
    return {"current_view_tokens": w[~mesh].sum() / total, "map_in_view": w[mesh & visible].sum() / total,
            "map_out_of_view": w[mesh & ~visible].sum() / total,
            "map_tokens_out_of_view": int((mesh & ~visible & mask).sum()), "map_tokens": int((mesh & mask).sum())}


def plot(cfg, record: dict, workspace, path: Path, title: str) -> None:
    xyz, names, mask = context_tokens(cfg, record["batch"], workspace)
    box = np.asarray(workspace)
    weights = record["weights"]
    top = weights[mask].max()
    fig, (ax, inset) = plt.subplots(1, 2, figsize=(12, 6.2), gridspec_kw={"width_ratios": [1.45, 1]})
    order = np.argsort(weights)  # strongest drawn last, on top
    for stream, marker in (("mesh", "o"), ("rgbd", "s"), ("ext", "^")):
        sel = order[(names[order] == stream) & mask[order]]
        if len(sel):
            sc = ax.scatter(xyz[sel, 0], xyz[sel, 1], c=weights[sel], s=4 + 250 * weights[sel] / top, marker=marker,
                            cmap="inferno", vmin=0, vmax=top, linewidths=0,
                            label=f"{'reconstruction' if stream == 'mesh' else 'current RGB-D' if stream == 'rgbd' else 'external'}"
                                  f" tokens ({len(sel)})")
    fig.colorbar(sc, ax=ax, fraction=0.04, label="attention weight (first cross-attention, mean over heads)")
    now, goal = record["state"].pos[0], record["keypose"].pos[0]
    if len(record["cue"]):
        ax.plot(record["cue"][:, 0], record["cue"][:, 1], "D", ms=11, mfc="none", mec="deepskyblue", mew=2,
                label="cue (target), privileged")
    ax.plot(*now[:2], "x", color="blue", ms=12, mew=3, label="gripper now")
    ax.plot(*goal[:2], "*", color="lime", ms=18, mec="k", label="predicted keypose")
    ax.set_xlim(box[0], box[3]), ax.set_ylim(box[1], box[4])
    ax.set_aspect("equal"), ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_facecolor("0.85")
    ax.legend(loc="lower left", fontsize=7)
    inset.imshow(record["rgb"]), inset.set_title("ego view at this decision", fontsize=9), inset.axis("off")
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path, dpi=110)


def pick_decision(decisions: list, phase: str, index: int | None) -> int:
    if index is not None:
        if not 0 <= index < len(decisions):
            raise SystemExit(f"--decision {index}: the episode took {len(decisions)} decisions")
        return index
    held = [i for i, d in enumerate(decisions) if d["held"]]
    if phase == "transport" and held:
        return held[min(2, len(held) - 1)]  # after grasp and lift: the carry decision
    return len(decisions) // 2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--phase", default="transport", choices=["transport", "middle"])
    parser.add_argument("--decision", type=int)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="eval or sampler override, e.g. --set eval.max_steps=300")
    args = parser.parse_args(argv)
    cfg, env, actor = load_actor(args.checkpoint, args.overrides)
    if "mesh" not in cfg.model.inputs:
        print(f"note: {cfg.variant} has no reconstruction tokens; only current-view tokens are shown")
    try:
        result = run_episode(env, actor, args.seed, cfg)
    finally:
        env.close()
    i = pick_decision(actor.decisions, args.phase, args.decision)
    split = attention_split(cfg, actor.decisions[i], env.spec.workspace)
    title = (f"{cfg.task.name} {cfg.variant}, seed {args.seed} ({'success' if result.success else result.failure_reason}),"
             f" decision {i + 1}/{len(actor.decisions)} at step {actor.decisions[i]['step']}\n"
             f"attention: current view {split['current_view_tokens']:.0%}, map in view {split['map_in_view']:.0%}, "
             f"map out of view {split['map_out_of_view']:.0%} ({split['map_tokens_out_of_view']} of "
             f"{split['map_tokens']} map tokens are out of view)")
    plot(cfg, actor.decisions[i], env.spec.workspace, args.out, title)
    print(f"wrote {args.out}: {title}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

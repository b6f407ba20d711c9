"""Prove a task needs memory: `python -m mindmap.sim.check_memory --task T --episodes 50`.

Runs the scripted expert over seeded episodes (seeds start at --seed-offset, default the demo seeds),
renders the ego camera on the recorded frames (every task.record_every steps plus keypose frames) and
uses the cue mask (segmentation of the task's memory cue) to report
  (a) the fraction of episodes where the cue is visible in the ego view before the decision
      (any frame before the first frame of a decisive phase; must be 100 %: the task is solvable), and
  (b) the fraction of ego frames during the decisive phases (default "transport") showing the cue
      (target <= 5 %: the policy must remember).
Generic over TaskEnv + experts that label keyposes with `expert.phase` (mindmap.sim.executor).
A frame shows the cue when at least --min-pixels cue pixels are visible.
Writes results/memory_check/<task>.csv (one row per episode) and <task>.json (the two figures).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mindmap import console
from mindmap.atomic import atomic_write_csv, atomic_write_text
from mindmap.cli import add_verbosity_arguments, apply_verbosity


def check_memory(task: str, episodes: int = 50, seed_offset: int = 0, decisive=("transport",),
                 min_pixels: int = 4, image_size: int = 128, out_dir: str | Path = "results/memory_check",
                 progress: bool = True) -> dict:
    from dataclasses import replace

    from tqdm import tqdm

    from mindmap.config import task_config
    from mindmap.sim import get_task
    from mindmap.sim.executor import run_expert_episode

    spec = get_task(task)
    cfg = replace(task_config(task), image_size=image_size)
    env = spec.make_env(cfg)
    rows = []
    try:
        for i in tqdm(range(episodes), desc=f"memory {task}", disable=not console.show_progress(progress)):
            seed = seed_offset + i
            env.reset(seed)
            decided = [False]

            def needed(phase) -> bool:  # render only the frames the two figures use: before and during decisions
                decided[0] = decided[0] or phase in decisive
                return phase in decisive or not decided[0]
            rec = run_expert_episode(env, spec.make_expert(env), cfg, record=True, record_external=False,
                                     record_filter=needed)
            visible = [int(f.cue_mask.sum()) >= min_pixels for f in rec.ego]
            is_decisive = [p in decisive for p in rec.frame_phases]
            first = next((k for k, d in enumerate(is_decisive) if d), len(visible))
            rows.append({"seed": seed, "success": int(rec.success),
                         "visible_before_decision": int(any(visible[:first])),
                         "decisive_frames": sum(is_decisive),
                         "decisive_frames_cue_visible": sum(v and d for v, d in zip(visible, is_decisive)),
                         "frames": len(visible)})
    finally:
        env.close()
    n_dec = sum(r["decisive_frames"] for r in rows)
    summary = {"task": task, "episodes": len(rows), "seed_offset": seed_offset, "decisive_phases": list(decisive),
               "min_pixels": min_pixels, "image_size": image_size,
               "cue_visible_before_decision": sum(r["visible_before_decision"] for r in rows) / max(1, len(rows)),
               "decisive_frames": n_dec,
               "decisive_frames_cue_visible_fraction":
                   sum(r["decisive_frames_cue_visible"] for r in rows) / max(1, n_dec),
               "expert_success": sum(r["success"] for r in rows) / max(1, len(rows))}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(out / f"{task}.csv", list(rows[0]) if rows else ["seed"], rows)
    atomic_write_text(out / f"{task}.json", json.dumps(summary, indent=2))
    return summary


def expert_success(task: str, episodes: int = 100, seed_offset: int = 0,
                   out_dir: str | Path = "results/memory_check", progress: bool = True) -> dict:
    """Expert success rate over seeded episodes without rendering; writes <task>_expert_success.json."""
    from collections import Counter

    from tqdm import tqdm

    from mindmap.config import task_config
    from mindmap.sim import get_task
    from mindmap.sim.executor import run_expert_episode

    spec = get_task(task)
    cfg = task_config(task)
    env = spec.make_env(cfg)
    reasons, steps = Counter(), []
    try:
        for i in tqdm(range(episodes), desc=f"expert {task}", disable=not console.show_progress(progress)):
            env.reset(seed_offset + i)
            rec = run_expert_episode(env, spec.make_expert(env), cfg, record=False)
            reasons[rec.failure_reason or "success"] += 1
            steps.append(rec.steps)
    finally:
        env.close()
    summary = {"task": task, "grasp_depth": cfg.grasp_depth, "episodes": episodes, "seed_offset": seed_offset,
               "success": reasons["success"] / max(1, episodes), "outcomes": dict(reasons),
               "mean_steps": sum(steps) / max(1, len(steps)), "max_steps": max(steps, default=0)}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / f"{task}_expert_success.json", json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.sim.check_memory", description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed-offset", type=int, default=0)
    parser.add_argument("--decisive", default="transport", help="comma-separated decisive phase labels")
    parser.add_argument("--min-pixels", type=int, default=4)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--out", default="results/memory_check")
    parser.add_argument("--success-only", action="store_true", help="only the expert success rate (no rendering)")
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    from mindmap.registry import RegistryError
    from mindmap.sim import get_task
    try:
        get_task(args.task)
    except RegistryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.success_only:
        s = expert_success(args.task, args.episodes, args.seed_offset, args.out)
        print(f"{args.task}: expert success {100 * s['success']:.1f} % over {args.episodes} seeds; {s['outcomes']}")
        return 0
    s = check_memory(args.task, args.episodes, args.seed_offset, tuple(args.decisive.split(",")),
                     args.min_pixels, args.image_size, args.out)
    print(f"{args.task}: (a) cue visible before the decision in {100 * s['cue_visible_before_decision']:.1f} % "
          f"of {s['episodes']} episodes; (b) cue visible in {100 * s['decisive_frames_cue_visible_fraction']:.2f} % "
          f"of {s['decisive_frames']} decisive-phase ego frames (expert success {100 * s['expert_success']:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

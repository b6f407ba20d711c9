"""Prove a task needs memory (CLI: `python tools/check_memory.py --task T --episodes 50`).

Runs the scripted expert over seeded episodes (seeds start at --seed-offset, default the demo seeds),
renders the ego camera on the recorded frames (every task.record_every steps plus keypose frames) and
uses the cue mask (segmentation of the task's memory cue) to report
  (a) the fraction of episodes where the cue is visible in the ego view before the decision
      (any frame before the first frame of a decisive phase; must be 100 %: the task is solvable), and
  (b) the fraction of ego frames during the decisive phases (default "transport") showing the cue
      (target <= 5 %: the policy must remember).
Generic over TaskEnv + experts that label keyposes with `expert.phase` (mindmap.tasks.executor).
A frame shows the cue when at least --min-pixels cue pixels are visible.
Writes results/memory_check/<task>.csv (one row per episode) and <task>.json (the two figures).
"""
from __future__ import annotations

import json
from pathlib import Path

from mindmap import console
from mindmap.atomic import atomic_write_csv, atomic_write_text
from mindmap.tasks import get_task, task_config
from mindmap.tasks.executor import run_expert_episode

CUE_MIN_PIXELS = 4  # a frame shows the cue when at least this many of its pixels are on it


def cue_in_view(cue_mask, min_pixels: int = CUE_MIN_PIXELS) -> bool:
    """Whether an ego frame's cue mask (H,W) shows the memory cue, by the memory check's rule."""
    return int(cue_mask.sum()) >= min_pixels


def check_memory(task: str, episodes: int = 50, seed_offset: int = 0, decisive=("transport",),
                 min_pixels: int = CUE_MIN_PIXELS, image_size: int = 128, out_dir: str | Path = "results/memory_check",
                 progress: bool = True) -> dict:
    from dataclasses import replace

    from tqdm import tqdm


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
            visible = [cue_in_view(f.cue_mask, min_pixels) for f in rec.ego]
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

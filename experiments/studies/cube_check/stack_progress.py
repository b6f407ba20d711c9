"""How far does a policy get on cube_stacking? The failure reason `dropped_object` lumps a green cube put down
beside the red one with a blue cube lost after green was stacked. This replays evaluation episodes and records,
per episode, whether green ever rested on red (and blue on green) ungrasped, and where each moved cube ended
relative to the cube it belongs on (horizontal distance, cm, world frame).

    .venv/bin/python experiments/studies/cube_check/stack_progress.py runs/train/<cube_stacking dir> N > results/cube_check/<name>.md

Seeds are the evaluation's first N (eval.seed_offset + i), with the evaluation's numerics, so each replay is
the logged episode (the table says the replayed reason).
"""

import numpy as np
from replay import open_replay

from mindmap.stages.evaluate import run_episode

cfg, env, actor, seeds = open_replay()
print("| seed | reason | decisions | green ever on red | blue ever on green | green to red (cm) | blue to green (cm) |\n"
      "|---|---|---|---|---|---|---|")
ever = {}  # colour -> rested on the cube below it, ungrasped, at some step of this episode
policy_on_step = actor.on_step


def track(step):
    policy_on_step(step)
    free = not env.held()
    ever["green"] |= free and env._on_top("green", "red")
    ever["blue"] |= free and env._on_top("blue", "green")


def miss(upper, lower):
    distance = 100 * np.linalg.norm(env.cube_pos(upper)[:2] - env.cube_pos(lower)[:2])
    return f"{distance:.1f}" if env.moved(upper) else "not moved"


actor.on_step = track
try:
    for seed in seeds:
        ever.update(green=False, blue=False)
        result = run_episode(env, actor, seed, cfg)
        reason = "success" if result.success else result.failure_reason
        print(f"| {seed} | {reason} | {result.decisions} | {ever['green']} | {ever['blue']} | {miss('green', 'red')} "
              f"| {miss('blue', 'green')} |", flush=True)
finally:
    env.close()

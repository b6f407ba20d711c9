"""Where does a cube_stacking policy let go of each cube? stack_progress.py says blue often ends 20-35 cm from
green; this says where instead. It replays evaluation episodes and, at every release (a cube grasped at one step
and not at the next), records which cube it was and the horizontal distance (cm, world frame) from the released
cube to the stack (the red cube, or green when blue is released over it), to each cube's spawn place, and to each
other cube now; the nearest is the release's "at".

    .venv/bin/python experiments/studies/cube_check/releases.py runs/train/<cube_stacking dir> N > results/cube_check/<name>.md

Seeds are the evaluation's first N (eval.seed_offset + i), with the evaluation's numerics, as stack_progress.py.
"""

import numpy as np
from replay import open_replay

from mindmap.stages.evaluate import run_episode
from mindmap.tasks.arm.cube_stacking import ORDER as COLOURS

cfg, env, actor, seeds = open_replay()
print("| seed | reason | step | cube | at | cm to: red now | green now | blue now | red spawn | green spawn "
      "| blue spawn | release height above table (cm) |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
state = {}  # colour held at the last step (or None), releases of this episode
policy_on_step = actor.on_step


def held_colour():
    held = [c for c in COLOURS if env.is_grasping(env.cubes[c])]
    return held[0] if held else None


def track(step):
    policy_on_step(step)
    now = held_colour()
    was = state["held"]
    if was is not None and now != was:
        xy = env.cube_pos(was)[:2]
        places = {f"{c} now": env.cube_pos(c)[:2] for c in COLOURS if c != was}
        places.update({f"{c} spawn": env.spawn_xy[c] for c in COLOURS})
        cm = {name: 100 * float(np.linalg.norm(xy - p)) for name, p in places.items()}
        state["releases"].append((step, was, min(cm, key=cm.get), cm,
                                  100 * (env.cube_pos(was)[2] - env.cube_pos("red")[2] + 0.025)))
    state["held"] = now


actor.on_step = track
try:
    for seed in seeds:
        state.update(held=None, releases=[])
        result = run_episode(env, actor, seed, cfg)
        reason = "success" if result.success else result.failure_reason
        for step, cube, at, cm, height in state["releases"] or [(None, "-", "-", {}, None)]:
            cells = [f"{cm[k]:.1f}" if k in cm else "" for k in
                     ("red now", "green now", "blue now", "red spawn", "green spawn", "blue spawn")]
            h = "" if height is None else f"{height:.1f}"
            print(f"| {seed} | {reason} | {step} | {cube} | {at} | " + " | ".join(cells) + f" | {h} |", flush=True)
finally:
    env.close()

"""How far off is a cube_stacking policy's grasp? releases.py found 12 of mindmap's 47 releases at the cube's own
spawn: the cube slipped out in the pick or the lift. This replays evaluation episodes and, at every grasp decision
(the hand open, the chosen keypose closed), measures the keypose against the cube nearest it: the horizontal offset
in the cube's frame (cm, along its two faces; the fingers close along one of them), the height of the keypose above
the cube's centre (cm), and the yaw error (deg, folded into [-45, 45) by the cube's 90 deg symmetry: the heading
of the hand's x axis against the cube's), and how far the keypose turns the hand from its yaw at the decision
(deg, folded alike: near 0 means the yaw error was already in the hand, set by an earlier decision). The outcome
follows that cube from the grasp decision: "never held" if it is not in the hand by the next grasp decision or
the episode's end, "carried" if it was let go (or the episode ended) more than 10 cm from where it was grasped,
"lost" if it was let go nearer (it slipped in the pick or the lift), "still held" if the episode ended with it in
the hand nearer; with the cube's highest point above the table while held (cm).

    .venv/bin/python experiments/studies/cube_check/grasp_error.py runs/train/<cube_stacking dir> N > results/cube_check/<name>.md

Seeds are the evaluation's first N, with the evaluation's numerics, as releases.py.
"""

import numpy as np
from replay import open_replay

from mindmap.geometry import yaw_from_quat_wxyz
from mindmap.stages.evaluate import run_episode
from mindmap.tasks.arm.cube_stacking import ORDER as COLOURS
from mindmap.tasks.arm.panda import TABLE_TOP

cfg, env, actor, seeds = open_replay()
print("| seed | step | cube | outcome | highest while held (cm) | offset along face a (cm) | along face b (cm) "
      "| height above centre (cm) | yaw error (deg) | turn at this decision (deg) |\n|---|---|---|---|---|---|---|---|---|---|")
grasp = {}  # the grasp being followed: seed, step, colour, measures, start xy, held, highest
choose, policy_on_step = actor.choose_next, actor.on_step


def report():
    if not grasp:
        return
    moved = np.linalg.norm(env.cube_pos(grasp["colour"])[:2] - grasp["xy"]) > 0.10
    in_hand = env.is_grasping(env.cubes[grasp["colour"]])
    outcome = ("never held" if not grasp["held"] else "carried" if moved else "still held" if in_hand else "lost")
    highest = f"{100 * grasp['highest']:.1f}" if grasp["held"] else ""
    print(f"| {grasp['seed']} | {grasp['step']} | {grasp['colour']} | {outcome} | {highest} | "
          + " | ".join(f"{x:.1f}" for x in grasp["measures"]) + " |", flush=True)
    grasp.clear()


def follow(step):
    policy_on_step(step)
    if not grasp:
        return
    holding = env.is_grasping(env.cubes[grasp["colour"]])
    if holding:
        grasp["held"] = True
        grasp["highest"] = max(grasp["highest"], env.cube_pos(grasp["colour"])[2] - TABLE_TOP)
    elif grasp["held"]:
        report()


def fold(angle: float) -> float:
    """An angle (rad) folded by the cube's 90 deg symmetry into [-45, 45) deg."""
    return float(np.degrees((angle + np.pi / 4) % (np.pi / 2) - np.pi / 4))


def measured_choose():
    hand = env.robot_state()
    was_open = hand.closedness.max() <= 0.5
    keypose = choose()
    if was_open and keypose.closedness[0] > 0.5:
        report()  # a new grasp ends the one followed
        pos = keypose.pos[0]
        colour = min(COLOURS, key=lambda c: np.linalg.norm(env.cube_pos(c)[:2] - pos[:2]))
        d = pos - env.cube_pos(colour)
        yaw = env.cube_yaw(colour)
        a = d[0] * np.cos(yaw) + d[1] * np.sin(yaw)
        b = -d[0] * np.sin(yaw) + d[1] * np.cos(yaw)
        turn = fold(yaw_from_quat_wxyz(keypose.quat[0]) - yaw_from_quat_wxyz(hand.quat[0]))
        grasp.update(seed=state["seed"], step=env.steps, colour=colour, xy=env.cube_pos(colour)[:2].copy(),
                     held=False, highest=0.0,
                     measures=(100 * a, 100 * b, 100 * d[2], fold(yaw_from_quat_wxyz(keypose.quat[0]) - yaw), turn))
    return keypose


state = {}
actor.choose_next, actor.on_step = measured_choose, follow
try:
    for seed in seeds:
        state["seed"] = seed
        run_episode(env, actor, seed, cfg)
        report()  # the episode ended while following one
finally:
    env.close()

"""Does robosuite's grasp check see the humanoid expert's grasp? success() is "in the target and not held()",
and evaluation stops at the first success, so a grasp held() misses counts a drill or stick that is still in
the hand as delivered. Per task.grasp_depth and evaluation seed: the grasping hand, control steps with the grasp
check True (the whole of held() before success_version 2), with held() True (since 2: the grasp check
or a hand commanded closed and touching the object) and with that hand touching the object (any hand geom), the
first step at which success() is True with the expert's phase then, and success at the end of the expert's plan.

    .venv/bin/python experiments/studies/success_check/held_probe.py TASK SEEDS DEPTH_CM [DEPTH_CM ...] > results/success_check/TASK.md
"""
import sys

from mindmap.tasks import get_task
from mindmap.tasks.executor import execute_keypose
from mindmap.variants import build_config

task, seeds, depths = sys.argv[1], int(sys.argv[2]), [float(d) / 100 for d in sys.argv[3:]]
print(f"{task}\n")
print("| grasp_depth (m) | seed | hand | steps grasp check | steps held() | steps touching "
      "| first success (step, phase) | success at end |")
print("|---|---|---|---|---|---|---|---|")
for depth in depths:
    cfg = build_config(task, preset="cpu", overrides=[f"task.grasp_depth={depth}"])
    env = get_task(task).make_env(cfg.task)
    obj = env.drill if task == "drill_in_box" else env.stick
    for seed in range(1_000_000, 1_000_000 + seeds):
        env.reset(seed)
        expert = get_task(task).make_expert(env)
        count = {"grasp": 0, "held": 0, "touch": 0, "first": None, "phase": None}

        def on_step(step):
            count["grasp"] += any(env.is_grasping(arm, obj) for arm in ("right", "left"))
            count["held"] += env.held()
            count["touch"] += env.touching(env.side, obj)
            if count["first"] is None and env.success():
                count["first"] = (step, count["phase"])

        while env.steps < cfg.task.max_steps:
            kp = expert.next_keypose()
            if kp is None:
                break
            count["phase"] = getattr(expert, "phase", None)
            execute_keypose(env, kp, cfg.task.keypose_timeout, on_step)
        print(f"| {depth} | {seed} | {env.side} | {count['grasp']} | {count['held']} | {count['touch']} | {count['first']} | {env.success()} |",
              flush=True)
    env.close()

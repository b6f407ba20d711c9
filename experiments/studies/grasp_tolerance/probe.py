"""How precise must a humanoid grasp (stick_in_bin, drill_in_box) be? The scripted expert, with its whole pick (approach, slide in,
close, lift) shifted by a horizontal offset of R cm in one of 8 directions, on held-out seeds. The policy's
offline grasp-keypose error is 1.2-1.3 cm median, 2 cm p90 (results/phase_check/); this says what such an
error costs when the expert does everything else right.

    .venv/bin/python experiments/studies/grasp_tolerance/probe.py [task=TASK] [base=DX_CM] R_CM [R_CM ...] > results/grasp_tolerance/stick_in_bin.md

task= is stick_in_bin (the default) or drill_in_box; both experts pick with HumanoidExpert.pick(arm, axis_point).

base=DX_CM first shifts every pick by DX_CM along world x (to find a nominal grasp with margin both ways).
along=palm shifts every seed's pick by R cm along the grasping hand's palm normal instead (the direction the hand
slides in: R > 0 deeper than the expert's grasp, R < 0 short of it; R may be negative).
depth=CM builds the task with task.grasp_depth = CM / 100: the expert's own grasp slides in that much further.
The tables here were measured on stick_in_bin v1; v2's expert aims GRASP_BACK = 2.5 cm behind the axis, i.e.
v1's base=-2.5, so on v2 the same numbers come from base=0.
"""
import sys
from collections import Counter

import numpy as np

from mindmap.stages.evaluate import ExpertActor, run_episode
from mindmap.tasks import get_task
from mindmap.tasks.humanoid.expert import GRASP_YAW, palm_normal
from mindmap.variants import build_config

SEEDS = range(1_000_000, 1_000_008)  # evaluation seeds; direction k * 45 deg for seed 1,000,000 + k


class OffsetActor(ExpertActor):
    """The scripted expert, its pick shifted by offset(seed, arm) (world metres)."""

    def __init__(self, env, offset):
        super().__init__(env)
        self.offset = offset

    def reset(self, seed):
        super().reset(seed)
        offset, pick = (lambda arm: self.offset(seed, arm)), self.expert.pick
        # an instance attribute wins over the class method, so the expert's own calls to self.pick are shifted
        self.expert.pick = lambda arm, axis_point: pick(arm, axis_point + offset(arm))


options = dict(a.split("=", 1) for a in sys.argv[1:] if "=" in a)  # task=..., base=..., in any order
radii = [a for a in sys.argv[1:] if "=" not in a]
task = options.get("task", "stick_in_bin")
base = float(options.get("base", 0.0)) / 100
along_palm = options.get("along") == "palm"
if options.get("along", "palm") != "palm":
    sys.exit(f"along={options['along']}: only along=palm is known")
depth = float(options.get("depth", 0.0)) / 100
cfg = build_config(task, preset="cpu", overrides=[f"task.grasp_depth={depth}"])
env = get_task(task).make_env(cfg.task)
print(f"{task} (task.grasp_depth {depth * 100:.1f} cm): picks shifted by {base * 100:.1f} cm along world x, then by "
      f"the offset{' along the palm normal (> 0: deeper)' if along_palm else ''}\n")
failed_column = "failed seeds (1,000,000 +)" if along_palm else "failed directions (deg, world: 0 = +x ahead, 90 = +y left)"
print(f"| offset (cm) | episodes | success | failure reasons | {failed_column} |\n|---|---|---|---|---|")
for r in (float(a) for a in radii):
    def offset(seed, arm):
        if along_palm:
            return r / 100 * palm_normal(arm, GRASP_YAW[arm]) + [base, 0.0, 0.0]
        a = np.radians(45.0 * (seed - SEEDS[0]))
        return np.array([np.cos(a) * r / 100 + base, np.sin(a) * r / 100, 0.0])
    actor = OffsetActor(env, offset)
    results = [run_episode(env, actor, seed, cfg) for seed in SEEDS]
    wins = sum(res.success for res in results)
    reasons = Counter(res.failure_reason for res in results if not res.success)
    failed = [(1 if along_palm else 45) * k for k, res in enumerate(results) if not res.success]
    print(f"| {r:.1f} | {len(results)} | {wins} | {', '.join(f'{k} {v}' for k, v in sorted(reasons.items()))} "
          f"| {', '.join(map(str, failed))} |", flush=True)
env.close()

"""MIKASA-Robo's Remember tasks (RememberColor3-VLA, RememberShape3-VLA). One object (a colour, or a shape) is shown
at the table's centre for 1-5 steps, every object is hidden for 1-5 more, then all three reappear elsewhere; the hand
must come to rest within 5 cm of the one shown. The cue (the shown object) is gone when the choice is made: what it
was must be remembered. Success is the suite's own (`info["success"]`), within its 25-step limit."""
from __future__ import annotations

import numpy as np

from mindmap.tasks.api import Keypose, ScriptedExpert
from mindmap.tasks.mikasa.env import MikasaEnv

TOUCH = 0.03       # metres above the chosen object's centre (the goal: within 5 cm of it)
BOB = 0.02         # metres: while the objects are hidden the hand moves this far up and back down
HOLD_STEPS = 2     # the touch keypose repeated: the robot comes to rest, as success requires


class RememberEnv(MikasaEnv):
    objects_attr = ""   # the suite's dict {index: actor} of the candidate objects
    answer_attr = ""    # the suite's tensor of the shown object's index

    def objects(self) -> dict:
        return {k: actor.name for k, actor in getattr(self.sim, self.objects_attr).items()}

    def target(self) -> str:
        return self.objects()[int(getattr(self.sim, self.answer_attr)[0])]

    def objects_shown(self) -> bool:
        """All candidates are back on the table (the choice phase); hidden ones sit 1000 m up."""
        return all(self.actor_pos(name)[2] < 1.0 for name in self.objects().values())

    def cue_actor_names(self) -> list[str]:
        cue_phase = int(self.sim.elapsed_steps[0]) < int(self.sim.cue_steps_per_env[0])
        return [self.target()] if cue_phase else []

    def failure_reason(self) -> str | None:
        tcp = self.robot_state().pos[0]
        near = [n for n in self.objects().values() if np.linalg.norm(self.actor_pos(n) - tcp) <= self.sim.GOAL_THRESH]
        if near and self.target() not in near:
            return "wrong_target"
        return super().failure_reason()


class RememberColorEnv(RememberEnv):
    env_id, objects_attr, answer_attr = "RememberColor3-VLA-v0", "cubes", "true_color_indices"


class RememberShapeEnv(RememberEnv):
    env_id, objects_attr, answer_attr = "RememberShape3-VLA-v0", "shape_actors", "true_shape_indices"


class RememberExpert(ScriptedExpert):
    """Bobs the hand 2 cm up and down above its start until the objects are back (a reached keypose costs no step,
    so waiting must move), then touches the one shown (privileged: the simulator's answer) and holds still."""

    def plan(self):
        env = self.env
        start = env.robot_state()
        up = Keypose(pos=start.pos + [0.0, 0.0, BOB], quat=start.quat.copy(), closedness=start.closedness.copy())
        while not env.objects_shown():
            yield "observe", up
            yield "observe", start
        touch = Keypose(pos=(env.actor_pos(env.target()) + [0.0, 0.0, TOUCH])[None], quat=start.quat.copy(),
                        closedness=np.zeros(1))
        for _ in range(1 + HOLD_STEPS):
            yield "transport", touch


ENVS = {"remember_color3": RememberColorEnv, "remember_shape3": RememberShapeEnv}


def make_env(task_cfg):
    from mindmap.tasks import get_task
    return ENVS[task_cfg.name](get_task(task_cfg.name), task_cfg)


def make_expert(env):
    return RememberExpert(env)

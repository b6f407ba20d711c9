"""cube_stacking: three coloured cubes at random places; stack green on red, then blue on green.

The red cube stays where it was spawned, so the stack's place is random. Memory: the expert carries a
cube with the hand pitched up ("stow" orientation, mindmap.tasks.arm.expert), so the wrist camera looks
away from the table during transport and the stack is out of view; cubes spawn at least MIN_SEP apart.
Cue (for cue_mask / the memory check): the stack = the red cube plus the cubes already placed on it.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import yaw_from_quat_wxyz
from mindmap.tasks import get_task
from mindmap.tasks.arm.expert import PickPlaceExpert, PickPlaceStep
from mindmap.tasks.arm.panda import TABLE_TOP, PandaTaskEnv, enable_torsional_friction

HALF = 0.025                    # cube half size, metres
PLACE_DROP = 0.012              # release height of a cube above the one below, metres
MIN_SEP = 0.20                  # minimum distance between cube centres, metres
REGION = ((-0.15, 0.04), (-0.26, 0.26))   # x, y spawn ranges (world metres): the hand stows and unstows everywhere
ORDER = ("red", "green", "blue")          # bottom to top
COLOURS = {"red": (0.85, 0.1, 0.1, 1), "green": (0.1, 0.75, 0.2, 1), "blue": (0.15, 0.3, 0.9, 1)}


class CubeStackingEnv(PandaTaskEnv):
    spawn_order = ORDER  # colour of each sampled spawn pose in turn; a permutation swaps cubes in the same scene

    def build_objects(self) -> list:
        from robosuite.models.objects import BoxObject
        self.cubes = {c: BoxObject(name=f"cube_{c}", size=[HALF] * 3, rgba=COLOURS[c], density=300.0,
                                   friction=(1.5, 0.01, 1e-4)) for c in ORDER}
        for cube in self.cubes.values():
            enable_torsional_friction(cube)
        return list(self.cubes.values())

    def place_objects(self, rng: np.random.Generator) -> None:
        points, tries = [], 0
        while len(points) < len(ORDER):  # rejection sampling of well-separated spawn points
            p = np.array([rng.uniform(*REGION[0]), rng.uniform(*REGION[1])])
            if all(np.linalg.norm(p - q) >= MIN_SEP for q in points):
                points.append(p)
            tries += 1
            if tries % 200 == 0:  # the first points can leave no room for the last: start over
                points = []
        for colour, p in zip(self.spawn_order, points):
            yaw = rng.uniform(-np.pi / 6, np.pi / 6)
            self.set_free_pose(self.cubes[colour], [p[0], p[1], TABLE_TOP + HALF + 0.001],
                               [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        self.spawn_xy = {colour: np.array(p) for colour, p in zip(self.spawn_order, points)}  # for failure_reason
        self.placed = ["red"]  # colours forming the stack so far (updated by the expert's plan)

    def cube_pos(self, colour: str) -> np.ndarray:
        return self.body_pos(self.cubes[colour].root_body)

    def cube_yaw(self, colour: str) -> float:
        return yaw_from_quat_wxyz(self.body_quat(self.cubes[colour].root_body))

    def cue_body_names(self) -> list[str]:
        return [self.cubes[c].root_body for c in self.placed]

    def _on_top(self, upper: str, lower: str) -> bool:
        d = self.cube_pos(upper) - self.cube_pos(lower)
        return bool(np.linalg.norm(d[:2]) < 0.02 and abs(d[2] - 2 * HALF) < 0.01)

    def held(self) -> bool:
        return any(self.is_grasping(c) for c in self.cubes.values())

    def moved(self, colour: str) -> bool:
        """Whether the cube left its spawn place (more than 1.5 cm, horizontally)."""
        return bool(np.linalg.norm(self.cube_pos(colour)[:2] - self.spawn_xy[colour]) > 0.015)

    def success(self) -> bool:
        return (not self.held() and self._on_top("green", "red") and self._on_top("blue", "green")
                and abs(self.cube_pos("red")[2] - (TABLE_TOP + HALF)) < 0.01)

    def failure_reason(self) -> str | None:
        if self.success():
            return None
        if abs(self.cube_pos("red")[2] - (TABLE_TOP + HALF)) > 0.01:
            return "stack_moved"
        if self.held():
            return "still_held"
        moved = [c for c in ("green", "blue") if self.moved(c)]
        if not moved:
            return "not_picked"
        for upper, lower in (("green", "red"), ("blue", "green")):
            if upper in moved and not self._on_top(upper, lower):
                return "dropped_object"  # moved, released, and not where it belongs
        return "timeout"


class CubeStackingExpert(PickPlaceExpert):
    """Privileged plan: look, then for green and blue: pick, lift, stow, carry, unstow over the stack, place."""

    def plan(self):
        env: CubeStackingEnv = self.env
        home = np.array([-0.05, 0.0, TABLE_TOP + 0.45])
        for colour, below in (("green", "red"), ("blue", "green")):
            # back to the look pose before every pick: the redundant arm drifts toward its joint limits
            # over long OSC sequences, and this posture makes the next pick reliable
            yield from self.look(home)
            pick = PickPlaceStep(obj_pos=lambda c=colour: env.cube_pos(c), obj_yaw=lambda c=colour: env.cube_yaw(c),
                                 grasp_dz=0.0, symmetric=np.pi / 2)
            yield from self.pick(pick)
            # released 12 mm above the cube below: pressed onto it (the old 4 mm), the fingers' release kicked
            # the cube off the stack (seeds 3, 9, 36, 44 of 50; all four succeed with the drop)
            place = lambda b=below: env.cube_pos(b) + np.array([0.0, 0.0, 2 * HALF + PLACE_DROP])
            yield from self.carry_and_place(place, place_yaw=lambda b=below: env.cube_yaw(b), symmetric=np.pi / 2,
                                            obj_pos=lambda c=colour: env.cube_pos(c))
            env.placed.append(colour)


ENV_CLASS = CubeStackingEnv


def make_env(task_cfg) -> CubeStackingEnv:
    return CubeStackingEnv(get_task("cube_stacking"), task_cfg)


def make_expert(env: CubeStackingEnv) -> CubeStackingExpert:
    return CubeStackingExpert(env)

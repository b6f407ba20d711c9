"""mug_in_drawer: put the mug into the one of two open-top bins ("drawers") that already holds mugs.

Two bins stand at the back left and back right of the table; a random one holds two mugs (the cue).
The mug to move starts near the front. The expert first looks at the whole table (both bins in view),
then picks the mug (bins out of view: they are far from the mug) and carries it with the hand stowed
(the wrist camera looks sideways-up, off the table), so during transport the target is out of view.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import yaw_from_quat_wxyz
from mindmap.tasks import get_task
from mindmap.tasks.arm.expert import PickPlaceExpert, PickPlaceStep
from mindmap.tasks.arm.objects import MUG_HALF_HEIGHT, mug, mug_body_offset, open_bin
from mindmap.tasks.arm.panda import TABLE_TOP, PandaTaskEnv, enable_torsional_friction

BIN_INNER = (0.09, 0.13)        # inner half extents (x, y), metres
BIN_WALL = 0.08                 # wall height, metres
BIN_X, BIN_Y = -0.12, 0.23      # bin centres at (BIN_X, +-BIN_Y) (+- jitter), world metres
BIN_JITTER = 0.02
MUG_REGION = ((0.04, 0.12), (-0.08, 0.08))   # x, y spawn ranges of the mug to move
SLOT_DY = 0.06                  # the free slot: inner half of the target bin (toward y = 0); decor mugs outer half


def _yaw_quat(yaw: float) -> list[float]:
    return [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


class MugInDrawerEnv(PandaTaskEnv):
    def build_objects(self) -> list:
        self.bins = [open_bin("bin_left", BIN_INNER, BIN_WALL, rgba=(0.55, 0.4, 0.25, 1)),
                     open_bin("bin_right", BIN_INNER, BIN_WALL, rgba=(0.55, 0.4, 0.25, 1))]
        self.mug = mug("mug", rgba=(0.95, 0.75, 0.1, 1))
        self.decor = [mug(f"decor_mug{i}", rgba=(0.2, 0.55, 0.85, 1)) for i in range(2)]
        for m in [self.mug] + self.decor:
            enable_torsional_friction(m)
        return self.bins + [self.mug] + self.decor

    @staticmethod
    def side(i: int) -> float:
        return 1.0 if i == 0 else -1.0  # bin 0 (left) at +y, bin 1 (right) at -y

    def bin_centre(self, i: int) -> np.ndarray:
        """Centre of bin i's floor top surface (world metres)."""
        return self.body_pos(self.bins[i].root_body) + np.array([0.0, 0.0, -BIN_WALL / 2 + 0.01])

    def place_objects(self, rng: np.random.Generator) -> None:
        model = self.sim.model
        for i, sign in enumerate((self.side(0), self.side(1))):
            bid = model.body_name2id(self.bins[i].root_body)
            jitter = rng.uniform(-BIN_JITTER, BIN_JITTER, size=2)
            model.body_pos[bid] = [BIN_X + jitter[0], sign * BIN_Y + jitter[1], TABLE_TOP + BIN_WALL / 2 + 0.001]
        self.target = int(rng.integers(2))
        self.sim.forward()  # body_xpos of the moved bins
        c, s = self.bin_centre(self.target), self.side(self.target)
        for k, dx in enumerate((-0.045, 0.045)):  # decor mugs side by side in the outer half, handles outward
            self.set_free_pose(self.decor[k], [c[0] + dx, c[1] + s * 0.065, c[2] + MUG_HALF_HEIGHT + 0.002],
                               _yaw_quat(s * np.pi / 2 + rng.uniform(-0.2, 0.2)))
        p = [rng.uniform(*MUG_REGION[0]), rng.uniform(*MUG_REGION[1]), TABLE_TOP + MUG_HALF_HEIGHT + 0.001]
        # handle within 50 deg of +x or -x: the gripper then yaws at most 50 deg (near 90 the wrist jams)
        yaw = rng.uniform(-np.radians(50), np.radians(50)) + np.pi * rng.integers(2)
        self.set_free_pose(self.mug, p, _yaw_quat(yaw))
        self.mug_spawn_xy = np.array(p[:2])  # tells "never picked up" from "dropped" in failure_reason

    # ------------------------------------------------------------ privileged state

    def mug_yaw(self) -> float:
        return yaw_from_quat_wxyz(self.body_quat(self.mug.root_body))

    def mug_axis_pos(self) -> np.ndarray:
        """Centre of the mug's cylindrical body (world metres): the grasp reference point."""
        w, x, y, z = self.body_quat(self.mug.root_body)
        rot_x_axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
        return self.body_pos(self.mug.root_body) + mug_body_offset() * rot_x_axis

    def mug_upright(self) -> bool:
        w, x, y, z = self.body_quat(self.mug.root_body)
        return 1 - 2 * (x * x + y * y) > np.cos(np.radians(30))  # local z vs world z

    def in_bin(self, i: int) -> bool:
        d = self.mug_axis_pos() - self.bin_centre(i)
        return bool(abs(d[0]) < BIN_INNER[0] and abs(d[1]) < BIN_INNER[1] and d[2] < BIN_WALL)

    def cue_body_names(self) -> list[str]:
        return [self.bins[self.target].root_body] + [m.root_body for m in self.decor]

    def success(self) -> bool:
        return self.in_bin(self.target) and self.mug_upright() and not self.is_grasping(self.mug)

    def failure_reason(self) -> str | None:
        if self.success():
            return None
        if self.in_bin(1 - self.target):
            return "wrong_target"
        if self.in_bin(self.target):
            return "toppled" if not self.mug_upright() else "timeout"
        if self.is_grasping(self.mug):
            return "still_held"
        if self.mug_axis_pos()[2] < TABLE_TOP + 0.06:  # on the table: where it started, or elsewhere
            moved = np.linalg.norm(self.body_pos(self.mug.root_body)[:2] - self.mug_spawn_xy)
            return "dropped_object" if moved > 0.015 else "not_picked"
        return "timeout"


class MugInDrawerExpert(PickPlaceExpert):
    """Privileged plan: look at both bins, pick the mug by its body, stow, carry, place in the free slot."""

    def plan(self):
        env: MugInDrawerEnv = self.env
        yield from self.look(np.array([-0.06, 0.0, TABLE_TOP + 0.45]))
        # fingers close across the body, perpendicular to the handle (gripper yaw = mug yaw, mod pi)
        yield from self.pick(PickPlaceStep(obj_pos=env.mug_axis_pos, obj_yaw=env.mug_yaw, grasp_dz=0.01,
                                           symmetric=np.pi))
        slot = lambda: env.bin_centre(env.target) + np.array([0.0, -env.side(env.target) * SLOT_DY,
                                                               MUG_HALF_HEIGHT + 0.006])
        # handle along world x (3.8 cm clear of the walls), fingers along y: they open freely in the slot
        yield from self.carry_and_place(slot, place_yaw=lambda: 0.0, symmetric=np.pi,
                                        obj_pos=env.mug_axis_pos)


ENV_CLASS = MugInDrawerEnv


def make_env(task_cfg) -> MugInDrawerEnv:
    return MugInDrawerEnv(get_task("mug_in_drawer"), task_cfg)


def make_expert(env: MugInDrawerEnv) -> MugInDrawerExpert:
    return MugInDrawerExpert(env)

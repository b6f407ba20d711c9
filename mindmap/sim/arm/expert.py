"""Scripted pick-and-place expert for the Panda tasks (privileged simulator state), with phase labels.

Every keypose carries a phase label (`expert.phase` after next_keypose()): look, approach, grasp, lift,
transport, place, release, retreat. "transport" is the decisive phase of the memory check: the hand is
pitched up (STOW orientation) so the wrist camera looks away from the table while carrying.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from mindmap.sim.api import Keypose
from mindmap.sim.arm.panda import DOWN_MAT, TABLE_TOP, rot_x, yaw_down_quat
from mindmap.sim.robosuite_env import mat_from_quat_wxyz, quat_wxyz_from_mat

CARRY_Z = TABLE_TOP + 0.30         # carry height of the grip site, world metres
APPROACH_DZ = 0.10                 # pre-grasp / pre-place height above the target, metres
STOW_ANGLE = np.radians(120.0)     # carrying: hand rolled about world x, wrist camera looks +y and 30 deg up


def stow_quat(angle: float = STOW_ANGLE) -> np.ndarray:
    """Pointing-down orientation rotated about world x: the camera's view leaves the table (fov 75 deg)."""
    return quat_wxyz_from_mat(rot_x(angle) @ DOWN_MAT)


def nearest_yaw(yaw: float, symmetric: float, reference: float = 0.0) -> float:
    """The yaw equivalent to `yaw` modulo `symmetric` (radians) that is closest to `reference`."""
    k = np.round((reference - yaw) / symmetric)
    return float(yaw + k * symmetric)


@dataclass
class PickPlaceStep:
    obj_pos: Callable[[], np.ndarray]       # world position of the object's grasp reference (centre)
    obj_yaw: Callable[[], float]            # object yaw about world z, radians
    grasp_dz: float = 0.0                   # grip-site height above obj_pos at grasp, metres
    symmetric: float = np.pi                # the object's yaw symmetry for the parallel gripper
    yaw_offset: float = 0.0                 # gripper yaw relative to the object's yaw


class PickPlaceExpert:
    """Subclasses write plan() as a generator of keyposes (built from look/pick/carry_and_place)."""

    def __init__(self, env):
        self.env = env
        self.phase: str | None = None
        self._plan: Iterator[tuple[str, Keypose]] | None = None
        self._grasp_offset = np.zeros(3)
        self._yaw = 0.0

    def next_keypose(self) -> Keypose | None:
        if self._plan is None:
            self._plan = self.plan()
        try:
            self.phase, kp = next(self._plan)
        except StopIteration:
            self.phase = None
            return None
        return kp

    def plan(self) -> Iterator[tuple[str, Keypose]]:
        raise NotImplementedError

    # ------------------------------------------------------------ building blocks

    @staticmethod
    def kp(pos, quat, closed: float) -> Keypose:
        return Keypose(pos=np.asarray(pos, float)[None], quat=np.asarray(quat, float)[None],
                       closedness=np.array([float(closed)]))

    def look(self, pos):
        yield "look", self.kp(pos, yaw_down_quat(0.0), 0.0)

    def pick(self, step: PickPlaceStep):
        self._yaw = nearest_yaw(step.obj_yaw() + step.yaw_offset, step.symmetric)
        down = yaw_down_quat(self._yaw)
        target = step.obj_pos() + np.array([0.0, 0.0, step.grasp_dz])
        yield "approach", self.kp(target + [0.0, 0.0, APPROACH_DZ], down, 0.0)
        yield "grasp", self.kp(step.obj_pos() + [0.0, 0.0, step.grasp_dz], down, 0.0)
        yield "grasp", self.kp(step.obj_pos() + [0.0, 0.0, step.grasp_dz], down, 1.0)
        rot = mat_from_quat_wxyz(self.env.robot_state().quat[0])
        self._grasp_offset = rot.T @ (step.obj_pos() - self.env.eef_pos())  # object in the grip-site frame
        eef = self.env.eef_pos()
        yield "lift", self.kp([eef[0], eef[1], CARRY_Z], stow_quat(), 1.0)  # lift and stow in one move

    def carry_and_place(self, place_pos: Callable[[], np.ndarray], place_yaw: Callable[[], float],
                        symmetric: float = np.pi, yaw_offset: float = 0.0):
        """place_pos(): where the carried object's reference point must end up (world metres)."""
        yaw = nearest_yaw(place_yaw() + yaw_offset, symmetric, reference=self._yaw)
        down = yaw_down_quat(yaw)
        goal = place_pos() - mat_from_quat_wxyz(down) @ self._grasp_offset
        yield "transport", self.kp([goal[0], goal[1], CARRY_Z], stow_quat(), 1.0)
        yield "place", self.kp(goal + [0.0, 0.0, 0.03], down, 1.0)  # unstow while descending
        yield "place", self.kp(goal, down, 1.0)
        yield "release", self.kp(goal, down, 0.0)
        yield "retreat", self.kp(goal + [0.0, 0.0, APPROACH_DZ], down, 0.0)

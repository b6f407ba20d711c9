"""Scripted pick-and-place expert for the Panda tasks (privileged simulator state), with phase labels.

Every keypose carries a phase label (`expert.phase` after next_keypose()): look, approach, grasp, lift,
transport, place, release, retreat. "transport" is the decisive phase of the memory check: the hand is
pitched up (STOW orientation) so the wrist camera looks away from the table while carrying.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from mindmap.geometry import mat_from_quat_wxyz, quat_wxyz_from_mat, rot_x, rot_z
from mindmap.tasks.api import Keypose, ScriptedExpert
from mindmap.tasks.arm.panda import DOWN_MAT, TABLE_TOP, yaw_down_quat

CARRY_Z = TABLE_TOP + 0.30         # carry height of the grip site, world metres
APPROACH_DZ = 0.10                 # pre-grasp height above the object, metres
PREPLACE_DZ = 0.12                 # unstow ends this high above the place pose: the stowed object clears walls
STOW_ANGLE = np.radians(120.0)     # carrying: hand rolled so the wrist camera looks sideways and 30 deg up
ROBOT_BASE_XY = np.array([-0.56, 0.0])  # Panda base on the table edge (world metres)


def stow_quat(pos, angle: float = STOW_ANGLE) -> np.ndarray:
    """Pointing-down orientation rolled by `angle` about the radial axis (robot base -> hand, horizontal).

    The wrist camera (fov 75 deg) then looks tangentially and 30 deg above the horizon: off the table.
    Rolling about the radial axis is what the Panda's wrist reaches reliably across the workspace.
    """
    a = float(np.arctan2(pos[1] - ROBOT_BASE_XY[1], pos[0] - ROBOT_BASE_XY[0]))
    return quat_wxyz_from_mat(rot_z(a) @ rot_x(angle) @ rot_z(-a) @ DOWN_MAT)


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


class PickPlaceExpert(ScriptedExpert):
    """Subclasses write plan() as a generator of keyposes (built from look/pick/carry_and_place)."""

    def __init__(self, env):
        super().__init__(env)
        self._grasp_offset = np.zeros(3)
        self._yaw = 0.0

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
        yield "lift", self.kp([eef[0], eef[1], CARRY_Z], down, 1.0)
        yield "lift", self.kp([eef[0], eef[1], CARRY_Z], stow_quat(eef), 1.0)  # stow from an upright arm

    def carry_and_place(self, place_pos: Callable[[], np.ndarray], place_yaw: Callable[[], float],
                        symmetric: float = np.pi, yaw_offset: float = 0.0, obj_pos: Callable | None = None):
        """place_pos(): where the carried object's reference point must end up (world metres).

        obj_pos() (the carried object's reference point) re-measures the grasp offset before each placing
        keypose, so slip in the fingers during stow/unstow does not move the placement.
        """
        yaw = nearest_yaw(place_yaw() + yaw_offset, symmetric, reference=self._yaw)
        down = yaw_down_quat(yaw)
        rot_down = mat_from_quat_wxyz(down)

        def goal() -> np.ndarray:
            if obj_pos is not None:
                rot = mat_from_quat_wxyz(self.env.robot_state().quat[0])
                self._grasp_offset = rot.T @ (obj_pos() - self.env.eef_pos())
            return place_pos() - rot_down @ self._grasp_offset

        g = goal()
        yield "transport", self.kp([g[0], g[1], CARRY_Z], stow_quat(g), 1.0)
        yield "place", self.kp(goal() + [0.0, 0.0, PREPLACE_DZ], down, 1.0)  # unstow while descending
        g = goal()
        yield "place", self.kp(g, down, 1.0)
        yield "release", self.kp(g, down, 0.0)
        yield "retreat", self.kp(g + [0.0, 0.0, APPROACH_DZ], down, 0.0)

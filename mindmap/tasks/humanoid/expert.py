"""Scripted humanoid expert building blocks (privileged state, a phase label per keypose): scan (head turns, hands
still), approach, grasp, lift, transport (the decisive phase of the memory check: the head looks straight ahead, so
targets beside the robot are out of view), place, release, retreat. Grasps are side grasps of a vertical cylinder
in the handshake orientation (mindmap.tasks.humanoid.gr1.HANDSHAKE); the idle hand holds its pose.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import rot_z
from mindmap.tasks.api import Keypose, ScriptedExpert
from mindmap.tasks.humanoid.gr1 import ARMS, HANDSHAKE, hand_quat

# Object axis relative to the grip site at grasp, in the grip frame (metres): along the fingers
# (-y) and in front of the palm (+z). Calibrated (lift trials) for a 17 mm radius cylinder.
GRASP_IN_HAND = np.array([0.0, -0.08, 0.065])
PREGRASP_BACKOFF = 0.09          # pre-grasp: this far further from the object along -palm normal, metres
LIFT_DZ = 0.12                   # lift height above the grasp, metres
GRASP_YAW = {"right": np.radians(25.0), "left": np.radians(-25.0)}   # fingers point forward-inward


def grasp_offset_world(arm: str, yaw: float) -> np.ndarray:
    """Object axis minus grip-site position (world metres) for `arm`'s handshake grasp at hand yaw `yaw`."""
    return rot_z(yaw) @ HANDSHAKE[arm] @ GRASP_IN_HAND


def palm_normal(arm: str, yaw: float) -> np.ndarray:
    return rot_z(yaw) @ HANDSHAKE[arm][:, 2]


class HumanoidExpert(ScriptedExpert):
    """Subclasses write plan() as a generator of (phase, Keypose) built from the helpers below."""

    def __init__(self, env):
        super().__init__(env)
        s = env.robot_state()   # the idle hand keeps its start pose throughout
        self.pos = s.pos.copy()
        self.quat = s.quat.copy()
        self.closed = np.zeros(2)
        self.yaw = 0.0

    # ------------------------------------------------------------ keypose helpers

    def kp(self, phase: str, arm: str | None = None, pos=None, quat=None, closed=None, yaw=None):
        """Update `arm`'s target (others keep theirs) and return (phase, Keypose)."""
        if arm is not None:
            e = ARMS.index(arm)
            if pos is not None:
                self.pos[e] = np.asarray(pos, float)
            if quat is not None:
                self.quat[e] = np.asarray(quat, float)
            if closed is not None:
                self.closed[e] = float(closed)
        if yaw is not None:
            self.yaw = float(yaw)
        return phase, Keypose(pos=self.pos.copy(), quat=self.quat.copy(), closedness=self.closed.copy(),
                              head_yaw=self.yaw)

    def scan(self, yaws):
        for y in yaws:
            yield self.kp("scan", yaw=y)

    def pick(self, arm: str, obj_axis_point: np.ndarray):
        """Side grasp: approach beside the object, slide in along the palm normal (task.grasp_depth further than
        the grasp offset puts the wrist), close, lift."""
        yaw = GRASP_YAW[arm]
        q = hand_quat(arm, yaw)
        wrist = obj_axis_point - grasp_offset_world(arm, yaw) + self.env.cfg.grasp_depth * palm_normal(arm, yaw)
        pre = wrist - PREGRASP_BACKOFF * palm_normal(arm, yaw)
        yield self.kp("approach", arm, pre + [0.0, 0.0, 0.03], q, 0.0, yaw=0.0)
        yield self.kp("approach", arm, pre, q, 0.0)
        yield self.kp("grasp", arm, wrist, q, 0.0)
        yield self.kp("grasp", arm, wrist, q, 1.0)
        yield self.kp("lift", arm, wrist + [0.0, 0.0, LIFT_DZ], q, 1.0)

    def carry_to(self, arm: str, target_axis_point: np.ndarray, carry_z: float, drop_dz: float,
                 hand_yaw: float | None = None):
        """Carry the grasped object so its axis point ends above target_axis_point, then release.

        The hand turns its fingers toward the target's azimuth through a waypoint at carry height (a
        straight move from the table to the side would sweep the object through the pedestal/box walls).
        hand_yaw: the fingers' final azimuth (radians); default: the target's azimuth seen from the robot.
        """
        az = float(np.arctan2(target_axis_point[1], target_axis_point[0])) if hand_yaw is None else hand_yaw
        mid_yaw = 0.5 * (GRASP_YAW[arm] + az)
        e = ARMS.index(arm)
        here = self.pos[e] + grasp_offset_world(arm, GRASP_YAW[arm])   # object axis point now
        mid_dir = np.array([np.cos(0.5 * (np.arctan2(here[1], here[0]) + az)),
                            np.sin(0.5 * (np.arctan2(here[1], here[0]) + az)), 0.0])
        r_mid = 0.5 * (np.linalg.norm(here[:2]) + np.linalg.norm(target_axis_point[:2]))
        mid = mid_dir * r_mid
        mid[2] = carry_z
        yield self.kp("transport", arm, mid - grasp_offset_world(arm, mid_yaw), hand_quat(arm, mid_yaw), 1.0, yaw=0.0)
        above = np.array([target_axis_point[0], target_axis_point[1], carry_z])
        yield self.kp("transport", arm, above - grasp_offset_world(arm, az), hand_quat(arm, az), 1.0)
        low = np.array([target_axis_point[0], target_axis_point[1], target_axis_point[2] + drop_dz])
        yield self.kp("place", arm, low - grasp_offset_world(arm, az), hand_quat(arm, az), 1.0)
        yield self.kp("release", arm, closed=0.0)
        away = self.pos[e] - 0.08 * palm_normal(arm, az)  # palm off the object before rising
        yield self.kp("retreat", arm, away)
        yield self.kp("retreat", arm, away + [0.0, 0.0, 0.08])

"""GR1 humanoid (fixed lower body) half of the TaskEnv: controller, state <-> action, hand orientations.

Robot: robosuite `GR1FixedLowerBody`, base (pelvis) at world (0, 0, 0.95), facing +x. Controller:
robosuite's BASIC composite controller = OSC_POSE per arm with ABSOLUTE WORLD-frame targets
(input_type="absolute", input_ref_frame="world"), JOINT_POSITION torso (held at 0) and head
(absolute [yaw, roll, pitch] radians; roll = pitch = 0). Action layout (30-d): right arm 0:6
(pos + axis-angle), left arm 6:12, torso 12:15, head 15:18, right hand 18:24, left hand 24:30.

End effectors (Keypose index 0 = right, 1 = left): the hands' grip sites `gripper0_{right,left}_grip_site`
(at the wrist flange of the Fourier hands), world metres, quaternions w-x-y-z. In the grip frame the
fingers extend along -y, the palm faces +z and the thumb sits toward -x. Closedness = the COMMANDED hand
state in [0, 1] (1 = fist); all six finger actuators get 2 * closedness - 1.
Head yaw: joint `robot0_head_yaw` in radians (+ = turn left, toward world +y); the ego camera
`robot0_robotview` (fovy 50, pitched ~54 deg down) is mounted on the head and turns with it.

The experts' building blocks are in humanoid/expert.py, the scene objects in humanoid/objects.py.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import look_at, mujoco_camera_rotation, quat_wxyz_from_mat, rot_z, rotvec_from_quat_wxyz
from mindmap.tasks.api import Keypose
from mindmap.tasks.robosuite_env import RobosuiteTaskEnv

BASE_POS = (0.0, 0.0, 0.95)            # robot base (pelvis) world position, metres
EEF_SITES = ("gripper0_right_grip_site", "gripper0_left_grip_site")
ARMS = ("right", "left")
HEAD_YAW_LIMIT = np.radians(88.0)       # joint range is +-90 deg; stay clear of the stop
ARM_KP = 1000.0                          # OSC stiffness; robosuite's 150 leaves cm-level sag near the midline
MAX_STEP_POS = 0.04                     # setpoint advance per control step, metres (0.8 m/s at 20 Hz)
MAX_STEP_ROT = 0.12                     # setpoint advance per control step, radians
EXTERNAL_CAMERA = "external_view"
# external camera: above and in front of the robot, looking back down at it (sees table and all boxes)
EXTERNAL_CAMERA_POS = (1.35, 0.0, 2.25)
EXTERNAL_CAMERA_TARGET = (0.05, 0.0, 0.95)

# Hand orientations (grip-site rotation matrices, world frame) at yaw 0: "handshake" pose, fingers
# forward (+x), thumb up, palm facing inward (right palm toward +y, left palm toward -y).
HANDSHAKE = {
    "right": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]),
    "left": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
}


def hand_quat(arm: str, yaw: float) -> np.ndarray:
    """Handshake orientation of `arm` turned by `yaw` (radians) about world z: fingers point at azimuth yaw."""
    return quat_wxyz_from_mat(rot_z(yaw) @ HANDSHAKE[arm])


def look_at_xyaxes(pos, target) -> str:
    """MuJoCo camera `xyaxes` for a camera at pos looking at target with world z up."""
    rotation = mujoco_camera_rotation(look_at(pos, target))
    return " ".join(f"{v:.4f}" for v in (*rotation[:, 0], *rotation[:, 1]))


def _slerp_toward(q_from: np.ndarray, q_to: np.ndarray, max_angle: float) -> np.ndarray:
    """Rotate q_from toward q_to (w-x-y-z) by at most max_angle radians."""
    from scipy.spatial.transform import Rotation, Slerp
    r0 = Rotation.from_quat(np.roll(q_from, -1))
    r1 = Rotation.from_quat(np.roll(q_to, -1))
    angle = (r0.inv() * r1).magnitude()
    if angle <= max_angle:
        return np.asarray(q_to, float)
    r = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))(max_angle / angle)
    return np.roll(r.as_quat(), 1)


def gr1_controller_config() -> dict:
    """BASIC composite controller with absolute world-frame arm targets and absolute head joints."""
    from robosuite.controllers import load_composite_controller_config
    cfg = load_composite_controller_config(controller="BASIC", robot="GR1FixedLowerBody")
    for arm in ARMS:
        cfg["body_parts"][arm]["input_type"] = "absolute"
        cfg["body_parts"][arm]["input_ref_frame"] = "world"
        cfg["body_parts"][arm]["kp"] = ARM_KP
    cfg["body_parts"]["head"]["input_type"] = "absolute"
    cfg["body_parts"]["torso"]["input_type"] = "absolute"  # zeros hold the torso upright
    for part in ("base", "legs"):  # GR1FixedLowerBody has neither: avoids robosuite's warnings
        cfg["body_parts"].pop(part, None)
    return cfg


class Gr1TaskEnv(RobosuiteTaskEnv):
    """RobosuiteTaskEnv for GR1FixedLowerBody: two hands + head yaw, humanoid tolerances.

    Targets are approached through a rate-limited setpoint (MAX_STEP_POS / MAX_STEP_ROT per control step)
    so that long keypose moves stay smooth and collision-free in between; a target within those limits
    is commanded directly.
    """

    robot = "GR1FixedLowerBody"
    ego_camera = "robot0_robotview"
    external_camera = EXTERNAL_CAMERA
    pos_tol = 0.01
    rot_tol_deg = 10.0
    yaw_tol_deg = 1.0
    closed_tol = 0.2
    finger_speed_tol = 0.3              # rad/s: the hands count as settled below this

    def controller_config(self) -> dict:
        return gr1_controller_config()

    def build_arena(self):
        from robosuite.models.arenas import EmptyArena
        from robosuite.utils.mjcf_utils import new_element
        self.rs.robots[0].robot_model.set_base_xpos(list(BASE_POS))
        arena = EmptyArena()
        arena.set_origin([0, 0, 0])
        arena.worldbody.append(new_element(
            "camera", name=EXTERNAL_CAMERA, mode="fixed", fovy="60",
            pos=" ".join(map(str, EXTERNAL_CAMERA_POS)),
            xyaxes=look_at_xyaxes(EXTERNAL_CAMERA_POS, EXTERNAL_CAMERA_TARGET)))
        return arena

    # ------------------------------------------------------------ ids (lazy: valid after any reset)

    def _ids(self):
        m = self.sim.model
        if getattr(self, "_ids_model", None) is not m:
            self._ids_model = m
            self._site_ids = [m.site_name2id(s) for s in EEF_SITES]
            self._yaw_qpos = m.get_joint_qpos_addr("robot0_head_yaw")
            robot = self.rs.robots[0]
            self._finger_qvel = np.concatenate([np.asarray(robot._ref_gripper_joint_vel_indexes[a]) for a in ARMS])
        return self._site_ids

    # ------------------------------------------------------------ state <-> action

    def on_reset(self) -> None:
        self._closedness = np.zeros(2)
        self._setpoint = None  # re-synced with the actual hand poses on the first action

    def head_yaw(self) -> float:
        self._ids()
        return float(self.sim.data.qpos[self._yaw_qpos])

    def robot_state(self) -> Keypose:
        d = self.sim.data
        ids = self._ids()
        closed = getattr(self, "_closedness", np.zeros(2))
        return Keypose(pos=np.stack([np.array(d.site_xpos[i]) for i in ids]),
                       quat=np.stack([quat_wxyz_from_mat(d.site_xmat[i]) for i in ids]),
                       closedness=np.array(closed, float), head_yaw=self.head_yaw())

    def action_for(self, target: Keypose) -> np.ndarray:
        if getattr(self, "_setpoint", None) is None:
            s = self.robot_state()
            self._setpoint = (s.pos.copy(), s.quat.copy())
        pos, quat = self._setpoint
        for e in range(2):  # advance the setpoint toward the target at a bounded rate
            d = np.asarray(target.pos[e], float) - pos[e]
            n = np.linalg.norm(d)
            pos[e] = pos[e] + (d if n <= MAX_STEP_POS else d * (MAX_STEP_POS / n))
            quat[e] = _slerp_toward(quat[e], np.asarray(target.quat[e], float), MAX_STEP_ROT)
        self._closedness = np.clip(np.asarray(target.closedness, float), 0.0, 1.0)
        yaw = float(np.clip((target.head_yaw + np.pi) % (2 * np.pi) - np.pi, -HEAD_YAW_LIMIT, HEAD_YAW_LIMIT))
        a = np.zeros(30)
        for e, sl in enumerate((slice(0, 6), slice(6, 12))):
            a[sl] = np.concatenate([pos[e], rotvec_from_quat_wxyz(quat[e])])
        a[15] = yaw                           # head [yaw, roll, pitch]; torso 12:15 stays 0
        a[18:24] = 2.0 * self._closedness[0] - 1.0
        a[24:30] = 2.0 * self._closedness[1] - 1.0
        return a

    def grippers_settled(self) -> bool:
        self._ids()
        return bool(np.all(np.abs(self.sim.data.qvel[self._finger_qvel]) < self.finger_speed_tol))

    # ------------------------------------------------------------ helpers for tasks and experts

    def hand_pose(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation matrix) of `arm`'s grip site, world frame."""
        i = self._ids()[ARMS.index(arm)]
        return np.array(self.sim.data.site_xpos[i]), np.array(self.sim.data.site_xmat[i]).reshape(3, 3)

    def hand_geom_names(self, arm: str) -> list[str]:
        g = self.rs.robots[0].gripper[arm]
        return [n for group in g.important_geoms.values() for n in group]

    def is_grasping(self, arm: str, mj_obj) -> bool:
        """Any finger and the thumb of `arm` touch mj_obj (robosuite's grasp check)."""
        return bool(self.rs._check_grasp(gripper=self.rs.robots[0].gripper[arm], object_geoms=mj_obj))

    def touching(self, arm: str, mj_obj) -> bool:
        return bool(self.rs.check_contact(self.hand_geom_names(arm), mj_obj))

    def holding(self, mj_obj) -> bool:
        """Either hand holds mj_obj: robosuite's grasp check, or the hand commanded closed (closedness >= 0.5)
        and touching it. The grasp check alone misses part of the GR1 hands' holds (results/success_check)."""
        closed = getattr(self, "_closedness", np.zeros(2))
        return any(self.is_grasping(arm, mj_obj) or (closed[e] >= 0.5 and self.touching(arm, mj_obj))
                   for e, arm in enumerate(ARMS))

"""Panda on a table with absolute world-frame OSC: the arm half of the TaskEnv (state <-> action).

State/action: one end effector = robosuite's grip site (between the fingertips), world metres, w-x-y-z;
closedness = the COMMANDED gripper state in [0, 1] (1 = closed; what the policy predicts, as in the
reference), and a keypose is reached only once the fingers have stopped moving.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import look_at, mujoco_camera_rotation, quat_wxyz_from_mat, rot_z, rotvec_from_quat_wxyz
from mindmap.tasks.api import Keypose
from mindmap.tasks.robosuite_env import RobosuiteTaskEnv

TABLE_SIZE = (0.8, 1.0, 0.05)          # metres (x, y, thickness)
TABLE_OFFSET = (0.0, 0.0, 0.8)         # table top at z = 0.8 m
TABLE_TOP = TABLE_OFFSET[2]

# robosuite's neutral Panda grip-site orientation: pointing straight down (site z = world -z),
# site x = world y; the fingers close along world x
DOWN_MAT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
KP, DAMPING = 800.0, 2.0   # OSC gains: reach 1 mm / 1 deg in ~15-25 steps (defaults 150/1 overshoot, ~35)


def yaw_down_quat(yaw: float) -> np.ndarray:
    """Gripper pointing down, rotated by `yaw` (radians) about world z from the neutral orientation."""
    return quat_wxyz_from_mat(rot_z(yaw) @ DOWN_MAT)


def camera_look_at(eye, target) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo camera pose (pos, w-x-y-z quat) at `eye` looking at `target`."""
    return np.asarray(eye, float), quat_wxyz_from_mat(mujoco_camera_rotation(look_at(eye, target)))


def enable_torsional_friction(mj_obj) -> None:
    """condim 4 on the object's collision geoms: the fingers resist it pivoting while the hand rolls."""
    for geom in mj_obj.get_obj().iter("geom"):
        if geom.get("group") != "1":  # group 1 = robosuite's visual-only copies
            geom.set("condim", "4")


class PandaTaskEnv(RobosuiteTaskEnv):
    robot = "Panda"
    ego_camera = "robot0_eye_in_hand"
    external_camera = "mindmap_external"   # added in build_arena: front-top view of the whole table
    pos_tol = 0.001
    rot_tol_deg = 1.0
    sim_timestep = 0.005                # 2.5x cheaper than robosuite's 0.002; grasps stay stable (measured)
    finger_speed_tol = 0.01             # m/s: fingers count as settled below this
    min_gripper_steps = 4               # control steps after a gripper command before it can count as done
    open_width = 0.075                  # metres between the finger joints when fully open (max ~0.08)

    def controller_config(self) -> dict:
        from robosuite.controllers import load_composite_controller_config
        cfg = load_composite_controller_config(controller=None, robot="Panda")
        cfg["body_parts"]["right"]["input_type"] = "absolute"   # targets, not deltas
        cfg["body_parts"]["right"]["input_ref_frame"] = "world"
        cfg["body_parts"]["right"]["kp"] = KP
        cfg["body_parts"]["right"]["damping_ratio"] = DAMPING
        return cfg

    def build_arena(self):
        from robosuite.models.arenas import TableArena
        robot_model = self.rs.robots[0].robot_model
        robot_model.set_base_xpos(robot_model.base_xpos_offset["table"](TABLE_SIZE[0]))
        arena = TableArena(table_full_size=TABLE_SIZE, table_friction=(1.0, 5e-3, 1e-4), table_offset=TABLE_OFFSET)
        arena.set_origin([0, 0, 0])
        pos, quat = camera_look_at((1.05, 0.0, 1.75), (-0.1, 0.0, TABLE_TOP))
        arena.set_camera("mindmap_external", pos=list(pos), quat=list(quat), camera_attribs={"fovy": "50"})
        return arena

    def on_reset(self) -> None:
        self._closedness = 0.0
        self._gripper_changed_at = -10**6
        robot = self.rs.robots[0]
        self._eef_site = robot.eef_site_id["right"]
        self._finger_qvel = np.asarray(robot._ref_gripper_joint_vel_indexes["right"])

    def robot_state(self) -> Keypose:
        d = self.sim.data
        return Keypose(pos=np.array(d.site_xpos[self._eef_site])[None],
                       quat=quat_wxyz_from_mat(d.site_xmat[self._eef_site])[None],
                       closedness=np.array([self._closedness]), head_yaw=0.0)

    def action_for(self, target: Keypose) -> np.ndarray:
        closedness = float(np.clip(target.closedness[0], 0.0, 1.0))
        if (closedness >= 0.5) != (self._closedness >= 0.5):
            self._gripper_changed_at = self.steps  # the fingers need a few steps before they even move
        self._closedness = closedness
        grip = 1.0 if self._closedness >= 0.5 else -1.0   # robosuite: -1 open, +1 close
        return np.concatenate([target.pos[0], rotvec_from_quat_wxyz(target.quat[0]), [grip]])

    def grippers_settled(self) -> bool:
        if self.steps - self._gripper_changed_at < self.min_gripper_steps:
            return False
        if self._closedness < 0.5 and self.finger_opening() < self.open_width:
            return False  # still opening: leaving now would drag the released object along
        return bool(np.all(np.abs(self.sim.data.qvel[self._finger_qvel]) < self.finger_speed_tol))

    def finger_opening(self) -> float:
        """Distance between the two finger joints' positions (metres; ~0.08 open, 0 closed empty)."""
        robot = self.rs.robots[0]
        q = self.sim.data.qpos[robot._ref_gripper_joint_pos_indexes["right"]]
        return float(q[0] - q[1])

    def eef_pos(self) -> np.ndarray:
        return np.array(self.sim.data.site_xpos[self._eef_site])

    def gripper_geom_names(self) -> list[str]:
        g = self.rs.robots[0].gripper["right"]
        return list(g.important_geoms["left_fingerpad"]) + list(g.important_geoms["right_fingerpad"])

    def is_grasping(self, mj_obj) -> bool:
        return bool(self.rs._check_grasp(gripper=self.rs.robots[0].gripper["right"], object_geoms=mj_obj))

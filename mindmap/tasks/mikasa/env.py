"""A MIKASA-Robo task as a TaskEnv (mindmap.tasks.api): the Panda's hand camera is the ego camera, the task's
fixed base camera the external one, and keyposes are absolute end-effector targets (ManiSkill's pd_ee_pose).

Frames and units: ManiSkill's world frame, metres, z up (the table top is z = 0, the robot base at x = -0.615).
Quaternions w-x-y-z (SAPIEN's order too). Cameras: OpenCV axes, cam_to_world = inverse of `extrinsic_cv`; depth
arrives in millimetres (int16) and is handed on in metres, 0 (no hit) as the far plane. The simulation runs on the
CPU (sim_backend and render_backend "cpu"), one environment; each step is one control step (20 Hz).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mindmap.geometry import angle_between_deg, mat_from_quat_wxyz
from mindmap.tasks.api import CameraFrame, Keypose, TaskSpec
from mindmap.tasks.mikasa.compat import import_suite

FAR_DEPTH = 100.0                 # metres, the cameras' far plane: where a ray hit nothing
GRIPPER_OPEN_WIDTH = 0.04         # metres per finger, the Panda's open gripper in ManiSkill


class MikasaEnv:
    """One MIKASA-Robo environment. Subclasses name the gymnasium id and the cue (cue_actor_names)."""

    env_id: str = ""
    pos_tol: float = 0.002          # metres: a keypose is reached within 2 mm ...
    rot_tol_deg: float = 2.0        # ... and 2 degrees
    closed_tol: float = 0.2

    def __init__(self, spec: TaskSpec, task_cfg):
        gym = import_suite()
        self.spec, self.cfg = spec, task_cfg
        size = int(task_cfg.image_size)
        self.gym_env = gym.make(self.env_id, num_envs=1, obs_mode="state_dict", sim_backend="cpu",
                                render_backend="cpu", control_mode="pd_ee_pose",
                                sensor_configs=dict(width=size, height=size))
        self.sim = self.gym_env.unwrapped
        self.step_limit = int(gym.spec(self.env_id).max_episode_steps)  # the suite's episode length
        self.seed: int | None = None
        self.steps = 0

    # ------------------------------------------------------------ hooks (override)

    def cue_actor_names(self) -> list[str]:
        """Actors that show the memory cue now (for cue_mask; diagnostics only)."""
        return []

    def failure_reason(self) -> str | None:
        return "timeout" if self.steps >= self.step_limit else None

    # ------------------------------------------------------------ TaskEnv

    def reset(self, seed: int) -> None:
        self.seed, self.steps = int(seed), 0
        self.gym_env.reset(seed=self.seed)
        self.succeeded = False

    def _camera(self, name: str) -> CameraFrame:
        sim = self.sim
        for obj in sim._hidden_objects:  # what ManiSkill hides from its sensors
            obj.hide_visual()
        sim.scene.update_render()
        camera = sim.scene.sensors[name]
        camera.capture()
        obs = camera.get_obs(rgb=True, depth=True, segmentation=True, position=False)
        params = sim.get_sensor_params()[name]
        depth = obs["depth"][0, ..., 0].cpu().numpy().astype(np.float32) / 1000.0
        seg = obs["segmentation"][0, ..., 0].cpu().numpy()
        world_to_cam = np.eye(4)
        world_to_cam[:3] = params["extrinsic_cv"][0].cpu().numpy()
        ids = {obj.name: i for i, obj in sim.segmentation_id_map.items()}
        robot = np.isin(seg, [ids[n] for n in sim.robot_link_names if n in ids])
        cue = np.isin(seg, [ids[n] for n in self.cue_actor_names() if n in ids])
        return CameraFrame(rgb=obs["rgb"][0].cpu().numpy().astype(np.uint8),
                           depth=np.where(depth > 0, depth, FAR_DEPTH).astype(np.float32),
                           intrinsics=params["intrinsic_cv"][0].cpu().numpy().astype(np.float64),
                           cam_to_world=np.linalg.inv(world_to_cam), robot_mask=robot, cue_mask=cue)

    def render_ego(self) -> CameraFrame:
        return self._camera("hand_camera")

    def render_external(self) -> CameraFrame:
        return self._camera("base_camera")

    def robot_state(self) -> Keypose:
        pose = self.sim.agent.tcp.pose.raw_pose[0].cpu().numpy().astype(np.float64)  # x y z, qw qx qy qz
        fingers = self.sim.agent.robot.get_qpos()[0, -2:].cpu().numpy()
        closedness = float(np.clip(1.0 - fingers.mean() / GRIPPER_OPEN_WIDTH, 0.0, 1.0))
        quat = pose[3:] / np.linalg.norm(pose[3:])
        quat = quat if quat[0] >= 0 else -quat  # the canonical hemisphere, as quat_wxyz_from_mat gives
        return Keypose(pos=pose[None, :3], quat=quat[None], closedness=np.array([closedness]))

    def step_toward(self, target: Keypose) -> None:
        """One control step of pd_ee_pose toward the absolute target. Its frame is the robot's root (the world
        shifted, not rotated) and its rotation three intrinsic XYZ Euler angles (R = Rx Ry Rz, pytorch3d's "XYZ")."""
        root = self.sim.agent.robot.root_pose.raw_pose[0].cpu().numpy()
        euler = Rotation.from_matrix(mat_from_quat_wxyz(target.quat[0])).as_euler("XYZ")
        action = np.concatenate([target.pos[0] - root[:3], euler,
                                 [1.0 - 2.0 * float(target.closedness[0] > 0.5)]])  # gripper: +1 open, -1 closed
        info = self.gym_env.step(action.astype(np.float32))[4]
        self.steps += 1
        if self.steps <= self.step_limit and bool(np.asarray(info["success"]).reshape(-1)[0]):
            self.succeeded = True  # success at any step within the suite's limit, as its evaluation counts it

    def reached(self, target: Keypose) -> bool:
        s = self.robot_state()
        return (np.linalg.norm(s.pos[0] - target.pos[0]) <= self.pos_tol
                and angle_between_deg(s.quat[0], target.quat[0]) <= self.rot_tol_deg
                and abs(s.closedness[0] - target.closedness[0]) <= self.closed_tol)

    def success(self) -> bool:
        """The suite's own success function met at some step within its step limit."""
        return self.succeeded

    def actor_pos(self, name: str) -> np.ndarray:
        return self.sim.scene.actors[name].pose.p[0].cpu().numpy().astype(np.float64)

    def close(self) -> None:
        self.gym_env.close()

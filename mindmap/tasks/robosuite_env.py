"""Shared robosuite/MuJoCo infrastructure for every task: rendering, numba guard, a TaskEnv base class.

Frames and units follow mindmap.tasks.api: world metres (z up), quaternions w-x-y-z, cameras in OpenCV
axes (x right, y down, z forward) with `cam_to_world` mapping camera to world coordinates, images with
row 0 at the top (robosuite's upside-down OpenGL buffers are flipped here), depth = metric z-depth
(pixels that hit nothing, e.g. the sky, hold the far plane: zfar * extent, hundreds of metres).

How to build a task on it (the humanoid engineer: subclass `RobosuiteTaskEnv`)
------------------------------------------------------------------------------
Class attributes to set:
  robot            robosuite robot name ("Panda", "GR1FixedLowerBody")
  ego_camera       MuJoCo camera name of the policy's view ("robot0_eye_in_hand", "robot0_robotview")
  external_camera  a fixed, table-facing camera (arena cameras such as "agentview", or one you add)
  pos_tol, rot_tol_deg, yaw_tol_deg, closed_tol   keypose-reached tolerances (metres, degrees, [0,1])
Methods to override (all receive/return world-frame quantities):
  controller_config()          robosuite composite controller config (absolute targets, world frame)
  build_arena()                a robosuite Arena; also place the robot base (self.rs.robots[0].robot_model)
  build_objects()              list of robosuite MujocoObjects (free joint = movable, joints=None = fixed)
  place_objects(rng)           set the episode's randomisation (qpos of free joints, model.body_pos of fixed
                               bodies); called inside every reset after the robot is reset; rng is seeded
  cue_body_names()             names of the bodies forming the memory cue THIS episode (for cue_mask)
  robot_state(), action_for(target)   state <-> robosuite action (the arm version is in mindmap.tasks.arm.panda)
  success(), failure_reason()
  needs_hard_reset(seed)       True only when the MJCF itself must change (default False: resets are soft)
  on_reset()                    per-episode bookkeeping (e.g. commanded gripper state) after each reset
  grippers_settled()           extra condition for reached() (the Panda waits for its fingers)
Optional class attributes: sim_timestep (physics dt, the Panda uses 0.005 s), settle_steps,
cheap_robot_render (draw the robot's collision geoms: its visual meshes cost 4x the render time).
Expose the env class as ENV_CLASS in the task module and keep the constructor signature
(spec, task_cfg, render=True): the numba warm-up subprocess builds ENV_CLASS(spec, cfg, render=False).
Everything else (reset(seed), render_ego/render_external -> api.CameraFrame with masks, step_toward,
reached, close) is generic. Rendering happens only when render_* is called: robosuite's camera
observations are disabled, so env.step is physics only. Experts should label each keypose with
`expert.phase` (str, set by next_keypose()); the decisive phase for the memory check is "transport"
(mindmap.tasks.check_memory); mindmap.tasks.executor runs episodes and records frames.

Numba guard (docs/platform.md): robosuite's numba helpers must not be COMPILED after a GL context exists,
otherwise depth/RGB come back corrupt on a cold numba cache. The base class builds the simulator without
a renderer, steps it (compiling or loading the helpers), and only then creates the offscreen context.
A robot first seen after a GL context already exists in this process is warmed in a subprocess, which
fills numba's on-disk cache (this process then only loads, which is safe).
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys

import numpy as np

from mindmap.config import TaskConfig
from mindmap.console import import_robosuite
from mindmap.geometry import angle_between_deg
from mindmap.tasks import get_task
from mindmap.tasks.api import CameraFrame, Keypose, TaskSpec
from mindmap.tasks.rendering import (GL_STATE, cheap_robot_rendering, ensure_render_context, geoms_of_bodies,
                                     render_camera, subtree_bodies)

import_robosuite()  # first: headless GL set up, later robosuite imports find it loaded and quiet

_WARMED_ROBOTS: set[str] = set()


# ---------------------------------------------------------------- the robosuite environment wrapper

@contextlib.contextmanager
def sim_timestep(dt: float):
    """robosuite reads its physics timestep from a module macro when building models and controllers."""
    import robosuite.macros as macros
    old = macros.SIMULATION_TIMESTEP
    macros.SIMULATION_TIMESTEP = dt
    try:
        yield
    finally:
        macros.SIMULATION_TIMESTEP = old


def _manipulation_env_class():
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.tasks import ManipulationTask

    class MindmapScene(ManipulationEnv):
        """A robosuite env whose scene and randomisation come from a RobosuiteTaskEnv (`task`)."""

        def __init__(self, task, **kwargs):
            self._task = task
            super().__init__(**kwargs)

        def _load_model(self):
            super()._load_model()
            arena = self._task.build_arena_for(self)
            self._task_objects = self._task.build_objects()
            self.model = ManipulationTask(mujoco_arena=arena,
                                          mujoco_robots=[r.robot_model for r in self.robots],
                                          mujoco_objects=self._task_objects)

        def _reset_internal(self):
            super()._reset_internal()
            self._task.sim = self.sim  # also during robosuite's own first reset inside __init__
            self._task.place_objects(self._task.rng)
            self.sim.forward()

        def reward(self, action=None):
            return 0.0

        def _check_success(self):
            return False

    return MindmapScene


class RobosuiteTaskEnv:
    """Generic TaskEnv over a robosuite ManipulationEnv; see the module docstring for what to override."""

    robot: str = "Panda"
    ego_camera: str = "robot0_eye_in_hand"
    external_camera: str = "agentview"
    pos_tol: float = 0.001          # metres
    rot_tol_deg: float = 1.0        # degrees
    yaw_tol_deg: float = 1.0        # degrees (head yaw, humanoid)
    closed_tol: float = 0.2         # closedness units
    control_freq: int = 20          # Hz
    sim_timestep: float = 0.002     # physics step, seconds (robosuite's macro, applied while building)
    settle_steps: int = 5           # physics-only control steps after placing objects
    cheap_robot_render: bool = True  # draw the robot's collision geoms, not its heavy visual meshes

    def __init__(self, spec: TaskSpec, task_cfg, render: bool = True):
        self.spec = spec
        self.cfg = task_cfg
        self.image_size = int(task_cfg.image_size)
        self.rng = np.random.default_rng(0)
        self.seed: int | None = None
        self.steps = 0  # control steps since reset
        Scene = _manipulation_env_class()
        with sim_timestep(self.sim_timestep):
            self.rs = Scene(self, robots=self.robot, controller_configs=self.controller_config(),
                            initialization_noise=None, use_camera_obs=False, has_renderer=False,
                            has_offscreen_renderer=False, hard_reset=False, ignore_done=True,
                            control_freq=self.control_freq, horizon=10_000, renderer="mujoco")
        self._disable_observables()
        self.sim = self.rs.sim
        self._warm_numba(in_process=not render or not GL_STATE["created"])
        self._robot_geoms = self._compute_robot_geoms()
        self._style_robot()
        self._cue_geoms = np.zeros(self.sim.model.ngeom, dtype=bool)
        if render:
            self.rs.has_offscreen_renderer = True  # robosuite may now (re)create contexts on hard resets
            ensure_render_context(self.sim)

    # ------------------------------------------------------------ hooks (override)

    def controller_config(self) -> dict:
        raise NotImplementedError

    def build_arena(self):
        raise NotImplementedError

    def build_arena_for(self, rs_env):
        self.rs = rs_env  # build_arena may need self.rs.robots (base placement) during construction
        return self.build_arena()

    def build_objects(self) -> list:
        return []

    def place_objects(self, rng: np.random.Generator) -> None:
        pass

    def cue_body_names(self) -> list[str]:
        return []

    def robot_state(self) -> Keypose:
        raise NotImplementedError

    def action_for(self, target: Keypose) -> np.ndarray:
        raise NotImplementedError

    def success(self) -> bool:
        raise NotImplementedError

    def failure_reason(self) -> str | None:
        return None

    def needs_hard_reset(self, seed: int) -> bool:
        return False

    def robot_body_prefixes(self) -> tuple[str, ...]:
        """Body-name prefixes of the robot (arm, gripper/hands, base) for robot_mask."""
        return ("robot0_", "gripper0_", "mobilebase0_", "fixed_mount0_")

    # ------------------------------------------------------------ generic TaskEnv

    def reset(self, seed: int) -> None:
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.rs.hard_reset = self.needs_hard_reset(self.seed)
        with sim_timestep(self.sim_timestep):  # a hard reset rebuilds the model from the macro
            self.rs.reset()  # calls place_objects(self.rng) inside
        self.sim = self.rs.sim
        if self.rs.hard_reset:
            ensure_render_context(self.sim)  # a new sim: new context, flags re-applied
            self._robot_geoms = self._compute_robot_geoms()
            self._style_robot()
        self.steps = 0
        self.on_reset()
        self._settle()
        self._cue_names = None  # body ids may differ after a hard reset: recompute on next render

    def on_reset(self) -> None:
        """Per-episode state of subclasses (commanded gripper etc.); called before settling."""

    def _settle(self) -> None:
        hold = self.robot_state()
        for _ in range(self.settle_steps):  # let placed objects come to rest; not counted as steps
            self.rs.step(self.action_for(hold))

    def render_ego(self) -> CameraFrame:
        return render_camera(self.sim, self.ego_camera, self.image_size, self._robot_geoms, self.cue_geoms())

    def render_external(self) -> CameraFrame:
        return render_camera(self.sim, self.external_camera, self.image_size, self._robot_geoms, self.cue_geoms())

    def cue_geoms(self) -> np.ndarray:
        """Bool lookup over geom ids for the current cue; recomputed only when cue_body_names() changes."""
        names = tuple(self.cue_body_names())
        if names != getattr(self, "_cue_names", None):
            self._cue_names = names
            self._cue_geoms = self._compute_cue_geoms()
        return self._cue_geoms

    def step_toward(self, target: Keypose) -> None:
        self.rs.step(self.action_for(target))
        self.steps += 1

    def reached(self, target: Keypose) -> bool:
        s = self.robot_state()
        for e in range(len(target.pos)):
            if np.linalg.norm(s.pos[e] - target.pos[e]) > self.pos_tol:
                return False
            if angle_between_deg(s.quat[e], target.quat[e]) > self.rot_tol_deg:
                return False
            if abs(float(s.closedness[e]) - float(target.closedness[e])) > self.closed_tol:
                return False
        if self.spec.has_head:
            dyaw = (s.head_yaw - target.head_yaw + np.pi) % (2 * np.pi) - np.pi
            if abs(np.degrees(dyaw)) > self.yaw_tol_deg:
                return False
        return self.grippers_settled()

    def grippers_settled(self) -> bool:
        return True

    def close(self) -> None:
        try:
            self.rs.close()
        except Exception:  # robosuite's close can fail on a half-built env; nothing to keep
            pass

    # ------------------------------------------------------------ helpers for subclasses

    def body_id(self, name: str) -> int:
        return self.sim.model.body_name2id(name)

    def body_pos(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xpos[self.body_id(name)])

    def body_quat(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.body_xquat[self.body_id(name)])  # MuJoCo stores w-x-y-z

    def set_free_pose(self, mj_obj, pos, quat_wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
        self.sim.data.set_joint_qpos(mj_obj.joints[0], np.concatenate([np.asarray(pos, float),
                                                                        np.asarray(quat_wxyz, float)]))

    def _disable_observables(self) -> None:
        for name in list(self.rs._observables):  # proprio sensors cost ms per step; state is read directly
            self.rs.modify_observable(name, "enabled", False)
            self.rs.modify_observable(name, "active", False)

    def _style_robot(self) -> None:
        if self.cheap_robot_render:
            cheap_robot_rendering(self.sim.model._model, self._robot_geoms)

    def _compute_robot_geoms(self) -> np.ndarray:
        model = self.sim.model
        prefixes = self.robot_body_prefixes()
        roots = [b for b in range(model.nbody) if (model.body_id2name(b) or "").startswith(prefixes)]
        return geoms_of_bodies(model._model, subtree_bodies(model._model, roots))

    def _compute_cue_geoms(self) -> np.ndarray:
        model = self.sim.model
        roots = [model.body_name2id(n) for n in self.cue_body_names()]
        if not roots:
            return np.zeros(model.ngeom, dtype=bool)
        return geoms_of_bodies(model._model, subtree_bodies(model._model, roots))

    def _warm_numba(self, in_process: bool) -> None:
        """Compile/load robosuite's numba helpers before any GL context (see module docstring)."""
        import numba
        if numba.config.DISABLE_JIT or self.robot in _WARMED_ROBOTS:
            return
        if not in_process:  # compiling here would corrupt rendering: fill the disk cache from a subprocess
            code = ("import sys; from mindmap.tasks.robosuite_env import warm_task_main; "
                    f"warm_task_main({self.spec.name!r})")
            subprocess.run([sys.executable, "-c", code], check=True, env=dict(os.environ),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        else:
            self.reset(0)  # reset + settle steps run the controller: numba compiles (or loads) here
        _WARMED_ROBOTS.add(self.robot)


def warm_task_main(task_name: str) -> None:
    """Subprocess entry: build the task without a renderer and step it (fills numba's disk cache).

    Task modules expose their env class as ENV_CLASS (constructed as ENV_CLASS(spec, task_cfg, render=False)).
    """
    import importlib

    spec = get_task(task_name)
    module = importlib.import_module(spec.make_env.__qualname__.rsplit(".", 1)[0])
    env = module.ENV_CLASS(spec, TaskConfig(name=task_name, image_size=64), render=False)
    env.close()

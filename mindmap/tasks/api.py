"""What every task environment hands the rest of the pipeline. Frames and units are stated here once.

World frame: robosuite's world (metres, z up). Quaternions: w-x-y-z. Cameras: OpenCV axes
(x right, y down, z forward), `cam_to_world` maps camera coordinates to world coordinates.
Images: row 0 is the top of the picture (robosuite's upside-down OpenGL images are flipped).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np


@dataclass
class CameraFrame:
    rgb: np.ndarray            # (H, W, 3) uint8
    depth: np.ndarray          # (H, W) float32, metric z-depth in metres
    intrinsics: np.ndarray     # (3, 3) float64, pixel = K @ (x/z, y/z, 1)
    cam_to_world: np.ndarray   # (4, 4) float64, OpenCV camera axes
    robot_mask: np.ndarray     # (H, W) bool, True on robot pixels (excluded from integration)
    cue_mask: np.ndarray       # (H, W) bool, True on the task's memory cue (diagnostics only)


@dataclass
class Keypose:
    """Robot state or action (they share one space). E end effectors (arm 1, humanoid 2: right, left)."""
    pos: np.ndarray            # (E, 3) end-effector positions, world metres
    quat: np.ndarray           # (E, 4) end-effector orientations, w-x-y-z, world frame
    closedness: np.ndarray     # (E,) gripper closedness in [0, 1] (1 = closed)
    head_yaw: float = 0.0      # radians in (-pi, pi]; 0 and ignored for arm tasks


@dataclass(frozen=True)
class TaskSpec:
    name: str
    robot: str                       # robosuite robot name
    num_eef: int                     # 1 (arm) or 2 (humanoid, right then left)
    has_head: bool                   # head yaw is part of state and action
    workspace: tuple[float, ...]     # (xmin, ymin, zmin, xmax, ymax, zmax) world metres
    make_env: Callable               # make_env(task_cfg) -> TaskEnv, imports robosuite lazily
    make_expert: Callable            # make_expert(env) -> Expert
    # bumped when the task's scene, physics or expert changes: its demos and all built from them are remade
    version: int = 1
    # bumped when its success rule changes: only evaluations are redone
    success_version: int = 1
    # TaskConfig values other than the dataclass defaults (saved configs without the field load with those)
    defaults: dict = field(default_factory=dict)


class TaskEnv(Protocol):
    spec: TaskSpec

    def reset(self, seed: int) -> None: ...
    def render_ego(self) -> CameraFrame: ...
    def render_external(self) -> CameraFrame: ...
    def robot_state(self) -> Keypose: ...
    def step_toward(self, target: Keypose) -> None: ...   # one control step toward an absolute target
    def reached(self, target: Keypose) -> bool: ...       # within the task's keypose tolerance
    def success(self) -> bool: ...
    def failure_reason(self) -> str | None: ...           # e.g. "dropped_object", "wrong_target"
    def close(self) -> None: ...
    # optional: step_limit (int), a benchmark's own episode length; evaluation stops there (eval.max_steps if shorter)


class Expert(Protocol):
    def next_keypose(self) -> Keypose | None: ...         # None when the scripted plan is finished


class ScriptedExpert:
    """An Expert whose subclass writes plan() as a generator of (phase, Keypose); the phase of the
    keypose being executed is readable as `self.phase` (the memory check and demo files use it)."""

    def __init__(self, env):
        self.env = env
        self.phase: str | None = None
        self._plan = None

    def next_keypose(self) -> Keypose | None:
        if self._plan is None:
            self._plan = self.plan()
        try:
            self.phase, keypose = next(self._plan)
        except StopIteration:
            self.phase = None
            return None
        return keypose

    def plan(self):
        raise NotImplementedError

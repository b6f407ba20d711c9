"""Task registry. Specs are light; robosuite is imported only when an env is made."""
from __future__ import annotations

import importlib
from dataclasses import replace

from mindmap.config import TaskConfig
from mindmap.registry import TASKS
from mindmap.tasks.api import CameraFrame, Keypose, TaskEnv, TaskSpec  # noqa: F401


def _lazy(module: str, attr: str):
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), attr)(*args, **kwargs)
    call.__qualname__ = f"{module}.{attr}"
    return call


def _register(name, robot, num_eef, has_head, workspace, module, **versions_and_defaults):
    TASKS.register(name)(TaskSpec(name, robot, num_eef, has_head, workspace, _lazy(module, "make_env"),
                                  _lazy(module, "make_expert"), **versions_and_defaults))


ARM_WORKSPACE = (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30)       # (xmin, ymin, zmin, xmax, ymax, zmax), world metres
HUMANOID_WORKSPACE = (-0.35, -0.75, 0.85, 0.70, 0.75, 1.55)

_register("cube_stacking", "Panda", 1, False, ARM_WORKSPACE, "mindmap.tasks.arm.cube_stacking",
          version=2)  # 2: a cube is released 12 mm above the stack
_register("mug_in_drawer", "Panda", 1, False, ARM_WORKSPACE, "mindmap.tasks.arm.mug_in_drawer")
# drill_in_box's grasp_depth: its v2 expert grasp fails 8 of 8 seeds 2 cm short of it and the policies close
# 1.4-2.1 cm short; 2.5 cm deeper it holds from 2 cm short to 2 cm deeper (results/grasp_tolerance/).
# `--set task.grasp_depth=0` is the v2 grasp.
_register("drill_in_box", "GR1FixedLowerBody", 2, True, HUMANOID_WORKSPACE, "mindmap.tasks.humanoid.drill_in_box",
          version=2,          # 2: the drill is released 3 cm above the box floor
          success_version=2,  # 2: a hand commanded closed and touching the object holds it too
          defaults={"grasp_depth": 0.025})
_register("stick_in_bin", "GR1FixedLowerBody", 2, True, HUMANOID_WORKSPACE, "mindmap.tasks.humanoid.stick_in_bin",
          version=2,          # 2: the pick aims 2.5 cm behind the stick's axis
          success_version=2)  # 2: as drill_in_box (robosuite's grasp check misses GR1 holds)

# MIKASA-Robo (the mikasa extra): ManiSkill's world, the table top at z = 0, the robot base at x = -0.615
MIKASA_WORKSPACE = (-0.45, -0.45, -0.02, 0.35, 0.45, 0.50)
for _name in ("remember_color3", "remember_shape3"):
    _register(_name, "Panda", 1, False, MIKASA_WORKSPACE, "mindmap.tasks.mikasa.remember")


def get_task(name: str) -> TaskSpec:
    return TASKS.get(name)


def task_versions(name: str) -> tuple[int, int]:
    """(task version, success-rule version) of task `name`; 1 and 1 for a name no spec is registered under."""
    spec = TASKS.get(name) if name in TASKS else None
    return (spec.version, spec.success_version) if spec else (1, 1)


def task_config(name: str) -> TaskConfig:
    """The TaskConfig of task `name`: the dataclass defaults, then its spec's defaults."""
    defaults = TASKS.get(name).defaults if name in TASKS else {}
    return replace(TaskConfig(name=name), **defaults)

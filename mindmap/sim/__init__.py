"""Task registry. Specs are light; robosuite is imported only when an env is made."""
from __future__ import annotations

import importlib

from mindmap.registry import TASKS
from mindmap.sim.api import CameraFrame, Keypose, TaskEnv, TaskSpec  # noqa: F401


def _lazy(module: str, attr: str):
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), attr)(*args, **kwargs)
    call.__qualname__ = f"{module}.{attr}"
    return call


def _register(name, robot, num_eef, has_head, workspace, module):
    TASKS.register(name)(TaskSpec(name, robot, num_eef, has_head, workspace,
                                  _lazy(module, "make_env"), _lazy(module, "make_expert")))


# workspace boxes: (xmin, ymin, zmin, xmax, ymax, zmax), world metres
_register("cube_stacking", "Panda", 1, False, (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30), "mindmap.sim.arm.cube_stacking")
_register("mug_in_drawer", "Panda", 1, False, (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30), "mindmap.sim.arm.mug_in_drawer")
_register("drill_in_box", "GR1FixedLowerBody", 2, True, (-0.35, -0.75, 0.85, 0.70, 0.75, 1.55), "mindmap.sim.humanoid.drill_in_box")
_register("stick_in_bin", "GR1FixedLowerBody", 2, True, (-0.35, -0.75, 0.85, 0.70, 0.75, 1.55), "mindmap.sim.humanoid.stick_in_bin")


def get_task(name: str) -> TaskSpec:
    return TASKS.get(name)

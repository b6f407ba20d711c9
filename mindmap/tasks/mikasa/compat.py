"""The workarounds MIKASA-Robo 1.0.0 / mani_skill 3.0.0b15 need on a CPU-only machine, applied once, before import.

- mani_skill calls torch.cuda.synchronize() after every sensor capture, which raises on a CPU build of torch: it is
  made a no-op, only when CUDA is unavailable.
- SAPIEN renders with Vulkan; on a machine without a GPU that is Mesa's lavapipe. tools/setup_mikasa.sh unpacks a
  Mesa recent enough for SAPIEN (Debian 12's own 22.3 is refused) into <venv>/mesa-lavapipe; its ICD file is used
  unless VK_ICD_FILENAMES already names one.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from mindmap.errors import MissingDependencyError

SETUP_HINT = "bash tools/setup_mikasa.sh"
LAVAPIPE_ICD = Path(sys.prefix) / "mesa-lavapipe" / "lvp_icd.json"
_DONE: list = []


def import_suite():
    """mani_skill's gymnasium registry with MIKASA's VLA tasks registered, after the workarounds."""
    if _DONE:
        return _DONE[0]
    if "VK_ICD_FILENAMES" not in os.environ and LAVAPIPE_ICD.is_file():
        os.environ["VK_ICD_FILENAMES"] = str(LAVAPIPE_ICD)
    import torch
    if not torch.cuda.is_available():
        torch.cuda.synchronize = lambda *args, **kwargs: None
    try:
        import gymnasium
        import mani_skill.envs  # noqa: F401  (registers ManiSkill's environments)
        import mikasa_robo_suite.vla.memory_envs  # noqa: F401  (registers the *-VLA-v0 tasks)
    except ImportError as err:
        raise MissingDependencyError(f"the MIKASA-Robo tasks need the mikasa extra ({err.name} is missing): "
                                     f"{SETUP_HINT}") from err
    _DONE.append(gymnasium)
    return gymnasium

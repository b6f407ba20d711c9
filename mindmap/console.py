"""What reaches the terminal: messages on stderr at a verbosity every CLI sets (-q / -v), results on stdout.

The verbosity lives in $MINDMAP_VERBOSITY (0 quiet, 1 default, 2 verbose) so spawned worker processes inherit it.
Quiet drops progress bars and messages (warnings and errors stay); verbose adds robosuite's own log lines.
`TQDM_DISABLE=1` turns the progress bars off at any verbosity.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import sys

VERBOSITY_ENV = "MINDMAP_VERBOSITY"
QUIET, NORMAL, VERBOSE = 0, 1, 2


def verbosity() -> int:
    value = os.environ.get(VERBOSITY_ENV, "")
    return int(value) if value in ("0", "1", "2") else NORMAL


def set_verbosity(level: int) -> None:
    os.environ[VERBOSITY_ENV] = str(level)
    _set_robosuite_log_level()


def _set_robosuite_log_level() -> None:
    logging.getLogger("robosuite_logs").setLevel(logging.INFO if verbosity() >= VERBOSE else logging.ERROR)


def info(message: str) -> None:
    """A progress message for the person at the terminal (stderr; silent with -q)."""
    if verbosity() >= NORMAL:
        print(message, file=sys.stderr, flush=True)


def show_progress(wanted: bool = True) -> bool:
    """Whether a progress bar the caller wants is drawn: not with -q, not with TQDM_DISABLE set."""
    disabled = os.environ.get("TQDM_DISABLE", "").lower() not in ("", "0", "false")
    return wanted and not disabled and verbosity() >= NORMAL


@contextlib.contextmanager
def quiet_import():
    """Hold back what a third-party import prints (robosuite's gymnasium and IK notices) unless verbose."""
    if verbosity() >= VERBOSE:
        yield
        return
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
        yield


def import_robosuite():
    """robosuite, imported headless (EGL) and without its start-up notices, its console log at ERROR unless verbose."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede any mujoco import
    if os.environ.get("CUDA_VISIBLE_DEVICES") == "":  # "no GPU" (set by submitit jobs): robosuite's EGL does int("")
        del os.environ["CUDA_VISIBLE_DEVICES"]
    with quiet_import():
        import robosuite
        import robosuite.wrappers  # noqa: F401  imported later by camera_utils; it prints the gymnasium notice
    _set_robosuite_log_level()
    return robosuite

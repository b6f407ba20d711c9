"""Keypose execution and whole episodes, shared by experts (demos) and policies (evaluation).

A keypose is an absolute world-frame target (api.Keypose). It is moved toward at the control rate
(env.step_toward) until env.reached(target) (the task's tolerance: arm 1 mm / 1 deg, humanoid
1 cm / 10 deg / 1 deg yaw; closedness within 0.2) or until `timeout` control steps (40) have passed.
Who picks the next keypose is pluggable: `run_episode(env, choose_next, ...)` takes any callable
returning a Keypose or None (done); `run_expert_episode` plugs in a scripted expert.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from mindmap.tasks.api import CameraFrame, Keypose


def execute_keypose(env, target: Keypose, timeout: int = 40,
                    on_step: Callable[[int], None] | None = None) -> int:
    """Step toward `target` until reached or `timeout` steps; returns control steps used.

    on_step(step_index) is called after each control step (step_index = env.steps, steps since reset),
    so callers render or integrate only on the steps they want.
    """
    used = 0
    while used < timeout and not env.reached(target):
        env.step_toward(target)
        used += 1
        if on_step is not None:
            on_step(env.steps)
    return used


@dataclass
class EpisodeRecord:
    """One episode. Frames are in time order; keypose 0 is the initial robot state (reached_frame 0)."""
    task: str
    seed: int
    success: bool = False
    failure_reason: str | None = None
    steps: int = 0                                              # control steps used
    ego: list[CameraFrame] = field(default_factory=list)         # recorded frames (empty if record=False)
    external: list[CameraFrame] = field(default_factory=list)
    states: list[Keypose] = field(default_factory=list)         # robot state at each recorded frame
    frame_steps: list[int] = field(default_factory=list)        # control step of each recorded frame
    frame_phases: list[str | None] = field(default_factory=list)  # phase of the keypose being executed
    keyposes: list[Keypose] = field(default_factory=list)       # commanded targets (0: initial state)
    keypose_phases: list[str | None] = field(default_factory=list)
    reached_frame: list[int] = field(default_factory=list)      # frame index recorded when keypose k ended
    keypose_steps: list[int] = field(default_factory=list)      # control steps each keypose took


def run_episode(env, choose_next: Callable[[], Keypose | None], task_cfg, record: bool = True,
                record_external: bool = True, phase: Callable[[], str | None] | None = None,
                seed: int | None = None, record_filter: Callable[[str | None], bool] | None = None) -> EpisodeRecord:
    """Run one episode on an env already reset (or pass `seed` to reset here).

    choose_next() is called each time the previous keypose is reached (or timed out); None ends the
    episode. With record=True a frame is rendered at step 0, every task_cfg.record_every control steps
    and whenever a keypose ends; phase() (optional) labels the keypose being executed.
    record_filter(phase) -> bool (optional) limits recording to the keyposes whose phase it accepts
    (diagnostics that need only some frames, e.g. the memory check); frame 0 is always recorded.
    """
    if seed is not None:
        env.reset(seed)
    rec = EpisodeRecord(task=env.spec.name, seed=int(env.seed if env.seed is not None else -1))
    phase = phase or (lambda: None)
    current_phase = ["start"]

    def grab() -> None:
        if rec.frame_steps and rec.frame_steps[-1] == env.steps:
            return  # this step is already recorded
        rec.frame_steps.append(env.steps)
        rec.frame_phases.append(current_phase[0])
        rec.states.append(env.robot_state())
        if record:
            rec.ego.append(env.render_ego())
            if record_external:
                rec.external.append(env.render_external())

    def wanted() -> bool:
        return record_filter is None or record_filter(current_phase[0])

    def on_step(step: int) -> None:
        if step % task_cfg.record_every == 0 and wanted():
            grab()

    grab()
    rec.keyposes.append(env.robot_state())
    rec.keypose_phases.append("start")
    rec.reached_frame.append(0)
    rec.keypose_steps.append(0)
    while env.steps < task_cfg.max_steps:
        target = choose_next()
        if target is None:
            break
        current_phase[0] = phase()
        budget = min(task_cfg.keypose_timeout, task_cfg.max_steps - env.steps)
        used = execute_keypose(env, target, budget, on_step)
        if wanted() or record_filter is None:
            grab()  # the frame right when the keypose is reached (or timed out)
        rec.keyposes.append(target)
        rec.keypose_phases.append(current_phase[0])
        rec.reached_frame.append(len(rec.frame_steps) - 1)
        rec.keypose_steps.append(used)
    rec.steps = env.steps
    rec.success = bool(env.success())
    rec.failure_reason = None if rec.success else (env.failure_reason() or "timeout")
    return rec


def run_expert_episode(env, expert, task_cfg, record: bool = True, record_external: bool = True,
                       seed: int | None = None, record_filter=None) -> EpisodeRecord:
    """run_episode with a scripted expert choosing keyposes (expert.phase labels them, if present)."""
    return run_episode(env, expert.next_keypose, task_cfg, record=record, record_external=record_external,
                       phase=lambda: getattr(expert, "phase", None), seed=seed, record_filter=record_filter)

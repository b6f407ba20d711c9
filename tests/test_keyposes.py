"""Keypose discovery: synthetic trajectories, then against the cube_stacking expert's own keyposes."""
import numpy as np
import pytest

from mindmap.tasks.keyposes import discover_keyposes, gripper_events, highest_points, yaw_extremes


def _traj():
    """Down to z=0 (frames 0-9), close at 10, lift to 0.3 (10-19), carry (20-29), down (30-39), open at 40."""
    z = np.concatenate([np.linspace(0.2, 0.0, 10), np.linspace(0.0, 0.3, 10), np.full(10, 0.3),
                        np.linspace(0.3, 0.05, 10), np.full(10, 0.05)])
    pos = np.zeros((50, 1, 3))
    pos[:, 0, 2] = z
    pos[20:30, 0, 0] = np.linspace(0, 0.3, 10)
    closed = np.zeros((50, 1))
    closed[10:40] = 1
    return pos, closed


def test_gripper_events_and_first_last():
    pos, closed = _traj()
    assert gripper_events(closed) == [10, 40]
    frames = discover_keyposes(pos, closed)
    assert {0, 9, 10, 39, 40, 49} <= set(frames)


def test_highest_point_between_grasps():
    pos, closed = _traj()
    tops = highest_points(pos, [0, 9, 10, 39, 40, 49])
    assert any(19 <= t <= 29 for t in tops), tops  # the top of the lift / carry at 0.3 m


def test_frames_around_events():
    pos, closed = _traj()
    frames = discover_keyposes(pos, closed, around=2)
    assert {7, 8, 9, 10, 11, 12} <= set(frames)


def test_head_turn_extremes():
    yaw = np.concatenate([np.linspace(0, 1.0, 20), np.linspace(1.0, -0.8, 30), np.full(10, -0.8)])
    yaw = yaw + np.random.default_rng(0).normal(0, 0.01, len(yaw))  # jitter below the threshold
    ext = yaw_extremes(yaw, np.radians(10))
    assert len(ext) == 2
    assert abs(ext[0] - 19) <= 2 and 47 <= ext[1] <= 59


@pytest.mark.slow
def test_matches_expert_keyposes():
    """Dense expert trajectory: gripper-event keyposes coincide with the expert's grasp/release keyposes."""
    from dataclasses import replace

    from mindmap.config import TaskConfig
    from mindmap.tasks import get_task
    from mindmap.tasks.executor import run_expert_episode
    spec = get_task("cube_stacking")
    cfg = replace(TaskConfig(name="cube_stacking", image_size=64), record_every=1)
    env = spec.make_env(cfg)
    try:
        env.reset(0)
        rec = run_expert_episode(env, spec.make_expert(env), cfg, record=False)  # states every step
    finally:
        env.close()
    assert rec.success
    pos = np.stack([s.pos for s in rec.states])
    closed = np.stack([s.closedness for s in rec.states])
    found = set(discover_keyposes(pos, closed))
    expert = rec.reached_frame
    # the expert's keyposes that change the gripper: grasp (close) and release (open)
    changes = [k for k in range(1, len(rec.keyposes))
               if rec.keyposes[k].closedness[0] != rec.keyposes[k - 1].closedness[0]]
    assert len(changes) == 4  # two grasps, two releases
    for k in changes:
        # the keypose before the change ends at the last frame with the old gripper state
        assert expert[k - 1] in found, (k, expert[k - 1], sorted(found))
    assert {0, len(rec.states) - 1} <= found
    # a highest point between each grasp and release lies at the expert's carry height
    z_tops = [pos[f, 0, 2] for f in found]
    from mindmap.tasks.arm.expert import CARRY_Z
    assert sum(z > CARRY_Z - 0.01 for z in z_tops) >= 2

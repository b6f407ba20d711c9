"""Humanoid tasks (GR1): one smoke-size demo per task through mindmap.demos, head camera, bimanual executor."""
import numpy as np
import pytest

pytest.importorskip("robosuite")

from mindmap.tasks.api import Keypose  # noqa: E402

SMOKE = ["task.image_size=64", "task.record_every=4"]   # 64 px, fewer rendered frames: keeps this test short


@pytest.mark.parametrize("task", ["drill_in_box", "stick_in_bin"])
def test_demo_episode_reloads_with_schema(task, tmp_path):
    from mindmap.data.demo_file import read_episode
    from mindmap.stages.demos import generate_demos
    from mindmap.variants import build_config

    cfg = build_config(task=task, preset="cpu", overrides=SMOKE)
    [path] = generate_demos(cfg, tmp_path, num=1, progress=False)
    ep = read_episode(path)
    T, K = ep.num_frames, ep.num_keyposes
    assert ep.success and ep.task == task and ep.num_eef == 2 and ep.has_head
    assert ep.ego.rgb.shape == (T, 64, 64, 3) and ep.ego.rgb.dtype == np.uint8
    assert ep.external is not None and ep.external.rgb.shape == (T, 64, 64, 3)
    assert ep.ego.depth.dtype == np.float32 and np.isfinite(ep.ego.depth).all()
    assert 0.05 < np.median(ep.ego.depth) < 3.0          # metric metres (head camera looks at a table ~0.6 m away)
    assert ep.eef_pos.shape == (T, 2, 3) and ep.eef_quat.shape == (T, 2, 4) and ep.closedness.shape == (T, 2)
    np.testing.assert_allclose(np.linalg.norm(ep.eef_quat, axis=-1), 1.0, atol=1e-4)
    assert ep.kp_pos.shape == (K, 2, 3) and ep.kp_head_yaw.shape == (K,) and len(ep.kp_phase) == K
    assert {"scan", "grasp", "transport", "place"} <= set(ep.kp_phase)
    assert np.abs(ep.head_yaw).max() > np.radians(60)    # the head scan actually happened
    assert ep.ego.robot_mask.any() and ep.ego.cue_mask.any()
    transport = np.zeros(T, dtype=bool)   # frames recorded while a transport keypose was executed
    for k, phase in enumerate(ep.kp_phase):
        if phase == "transport":
            transport[ep.reached_frame[k - 1] + 1: ep.reached_frame[k] + 1] = True
    assert transport.any()
    assert not ep.ego.cue_mask[transport].any(axis=(1, 2)).any()   # the cue is out of view while carrying


@pytest.fixture(scope="module")
def env():
    from mindmap.config import TaskConfig
    from mindmap.tasks import get_task
    e = get_task("stick_in_bin").make_env(TaskConfig(name="stick_in_bin", image_size=64))
    yield e
    e.close()


def _yaw_of_view(frame) -> float:
    forward = frame.cam_to_world[:3, 2]                   # OpenCV z axis = viewing direction, world frame
    return float(np.arctan2(forward[1], forward[0]))


def test_head_yaw_turns_head_camera(env):
    from mindmap.tasks.executor import execute_keypose
    env.reset(0)
    before = env.render_ego()
    s = env.robot_state()
    target = Keypose(pos=s.pos, quat=s.quat, closedness=s.closedness, head_yaw=0.6)
    execute_keypose(env, target, timeout=40)
    after = env.render_ego()
    assert abs(env.robot_state().head_yaw - 0.6) < np.radians(1.0)
    assert abs(_yaw_of_view(after) - _yaw_of_view(before) - 0.6) < np.radians(3.0)
    assert not np.array_equal(before.rgb, after.rgb)


def test_executor_reaches_bimanual_pose_and_yaw(env):
    from mindmap.tasks.executor import execute_keypose
    from mindmap.tasks.humanoid.gr1 import hand_quat
    env.reset(1)
    s = env.robot_state()
    pos = s.pos + np.array([[0.06, -0.04, 0.05], [0.04, 0.05, 0.03]])
    quat = np.stack([hand_quat("right", np.radians(-15.0)), hand_quat("left", np.radians(15.0))])
    target = Keypose(pos=pos, quat=quat, closedness=np.zeros(2), head_yaw=-0.4)
    used = execute_keypose(env, target, timeout=40)
    assert env.reached(target) and used < 40
    r = env.robot_state()
    assert np.linalg.norm(r.pos - pos, axis=1).max() < 0.01
    assert abs(r.head_yaw + 0.4) < np.radians(1.0)


def test_sample_bin_place_is_the_bin_an_episode_gets(env):
    from mindmap.tasks.humanoid.stick_in_bin import sample_bin_place
    for seed in (3, 1000001):  # tools replay eval seeds' bins without building the scene
        env.reset(seed)
        centre, side = sample_bin_place(np.random.default_rng(seed))
        np.testing.assert_allclose(env.bin_centre[:2], centre, atol=1e-9)
        assert side == env.side and (side == "left") == (centre[1] > 0)


def test_grasp_depth_slides_the_experts_grasp_along_the_palm_normal(env):
    """task.grasp_depth moves the expert's slide-in (pre-grasp and grasp) by that many metres along the grasping
    hand's palm normal and leaves the rest of the plan alone; the arm tasks reject it."""
    from dataclasses import replace

    from mindmap.config import ConfigError
    from mindmap.tasks import get_task
    from mindmap.tasks.humanoid.expert import GRASP_YAW, palm_normal
    from mindmap.variants import build_config

    def plan(depth):
        env.cfg = replace(env.cfg, grasp_depth=depth)
        env.reset(5)
        return [(phase, kp.pos.copy()) for phase, kp in get_task("stick_in_bin").make_expert(env).plan()]

    try:
        base, deeper = plan(0.0), plan(0.03)
    finally:
        env.cfg = replace(env.cfg, grasp_depth=0.0)
    arm = ("right", "left").index(env.side)
    shift = 0.03 * palm_normal(env.side, GRASP_YAW[env.side])
    assert [p for p, _ in base] == [p for p, _ in deeper]
    for (phase, a), (_, b) in zip(base, deeper):
        if phase in ("approach", "grasp"):
            np.testing.assert_allclose(b[arm] - a[arm], shift, atol=1e-9)
        elif phase == "scan":
            np.testing.assert_allclose(b, a, atol=1e-9)
    with pytest.raises(ConfigError, match="only the humanoid side grasps"):
        build_config("cube_stacking", overrides=["task.grasp_depth=0.02"])


@pytest.mark.slow
def test_a_closed_hand_on_the_stick_in_the_bin_is_not_a_success(env):
    """Rule 2 (its success_version 2) on the simulated hand: the expert carries the stick over the bin, the hand,
    still closed on it (contact in MuJoCo), lowers it into the bin, and the episode is not a success yet
    ("still_held"); once the hand has opened, the same stick in the bin is one."""
    from mindmap.tasks import get_task
    from mindmap.tasks.executor import execute_keypose
    env.reset(0)
    expert = get_task("stick_in_bin").make_expert(env)
    while (keypose := expert.next_keypose()) is not None and expert.phase != "release":
        execute_keypose(env, keypose, timeout=env.cfg.keypose_timeout)
    assert expert.phase == "release", "the expert's plan ends before it lets go"
    arm = ("right", "left").index(env.side)
    for _ in range(3):  # the expert holds the stick above the rim; a policy that lowers it further, still closed:
        if env.in_bin():
            break
        lower = env.robot_state()
        lower.pos = lower.pos - np.array([[0.0, 0.0, 0.03] if e == arm else [0.0, 0.0, 0.0] for e in range(2)])
        execute_keypose(env, lower, timeout=env.cfg.keypose_timeout)
    assert env._closedness[arm] == 1.0 and env.touching(env.side, env.stick)  # a real hand, closed on the stick
    assert env.in_bin() and env.held() and not env.success() and env.failure_reason() == "still_held"
    execute_keypose(env, keypose, timeout=env.cfg.keypose_timeout)  # the hand opens
    for _ in range(10):  # the stick settles
        env.step_toward(env.robot_state())
    assert not env.held() and env.in_bin() and env.success() and env.failure_reason() is None

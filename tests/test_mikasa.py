"""The MIKASA-Robo tasks (the mikasa extra) behind the TaskEnv interface: reset and world-frame keyposes, the hand
camera's RGB-D against the simulator's objects, an expert demo and the memory check. Without the extra these tests
skip; with MINDMAP_REQUIRE_MIKASA=1 (as .ci/run sets) they fail instead, so CI cannot skip them."""
import os
import sys
from dataclasses import replace

import numpy as np
import pytest

from mindmap.errors import MissingDependencyError
from mindmap.geometry import pixels_to_world
from mindmap.tasks import get_task, task_config
from mindmap.tasks.api import Keypose


def _suite_problem() -> str | None:
    try:
        from mindmap.tasks.mikasa.compat import import_suite
        import_suite()
    except MissingDependencyError as err:
        return str(err)
    return None


PROBLEM = _suite_problem()
if PROBLEM and os.environ.get("MINDMAP_REQUIRE_MIKASA") == "1":
    raise RuntimeError(f"MINDMAP_REQUIRE_MIKASA=1 but {PROBLEM}")
needs_suite = pytest.mark.skipif(PROBLEM is not None, reason=PROBLEM or "")


@pytest.fixture(scope="module")
def env():
    spec = get_task("remember_color3")
    env = spec.make_env(replace(task_config("remember_color3"), image_size=64))
    yield env
    env.close()


def backproject(frame, mask: np.ndarray) -> np.ndarray:
    """World points (N,3) of the masked pixels (OpenCV: pixel (row v, column u) is the image point (u, v))."""
    v, u = np.nonzero(mask)
    return pixels_to_world(u, v, frame.depth[v, u], frame.intrinsics, frame.cam_to_world)


@needs_suite
def test_reset_is_seeded_and_keyposes_are_world_frame_targets(env):
    env.reset(3)
    start, answer = env.robot_state(), env.target()
    env.reset(3)
    assert np.allclose(env.robot_state().pos, start.pos) and env.target() == answer and env.steps == 0
    assert abs(np.linalg.norm(start.quat[0]) - 1) < 1e-6 and start.quat[0, 0] >= 0  # w-x-y-z, canonical
    target = Keypose(pos=start.pos + [0.05, -0.03, 0.04], quat=start.quat.copy(), closedness=np.zeros(1))
    for _ in range(30):
        env.step_toward(target)
    assert env.steps == 30 and env.reached(target)
    tcp = env.sim.agent.tcp.pose.p[0].numpy()
    assert np.linalg.norm(tcp - target.pos[0]) < 1e-3  # the simulator's own TCP, in its world frame


@needs_suite
def test_the_hand_cameras_rgbd_lands_on_the_simulators_objects(env):
    env.reset(0)
    frame = env.render_ego()  # the cue phase: the shown object at the table's centre
    assert frame.rgb.shape == (64, 64, 3) and frame.rgb.dtype == np.uint8 and frame.depth.dtype == np.float32
    assert frame.cue_mask.sum() >= 4, "the cue is in the hand camera's view at the start"
    cue = backproject(frame, frame.cue_mask)
    centre = env.actor_pos(env.target())
    assert np.linalg.norm(cue[:, :2].mean(axis=0) - centre[:2]) < 0.01
    assert abs(cue[:, 2].max() - (centre[2] + env.sim.CUBE_HALFSIZE)) < 0.01  # the top face
    table = backproject(frame, ~frame.cue_mask & ~frame.robot_mask & (frame.depth < 10))
    assert np.mean(np.abs(table[:, 2]) < 0.005) > 0.6  # most of the rest is the table top, z = 0
    target = Keypose(pos=env.robot_state().pos, quat=env.robot_state().quat, closedness=np.zeros(1))
    while not env.objects_shown():
        env.step_toward(target)
    later = env.render_ego()
    assert later.cue_mask.sum() == 0  # the cue is gone once the choice begins


@needs_suite
@pytest.mark.slow
def test_an_expert_demo_succeeds_and_the_cue_is_seen_before_the_choice_only(tmp_path):
    from mindmap.data.demo_file import read_episode
    from mindmap.stages.demos import generate_demos
    from mindmap.tasks.check_memory import check_memory, cue_in_view
    from mindmap.variants import build_config
    cfg = build_config("remember_color3", preset="smoke", overrides=["task.image_size=64"])
    (demo,) = generate_demos(cfg, tmp_path / "demos", num=1, progress=False, workers=1)
    episode = read_episode(demo)
    assert episode.success and episode.num_keyposes >= 3 and episode.step[-1] <= 25  # within the suite's limit
    assert episode.external is not None and episode.ego.depth.max() <= 100.0
    phases = episode.kp_phase
    assert phases[-1] == "transport" and "observe" in phases
    seen = [cue_in_view(m) for m in episode.ego.cue_mask]
    assert seen[0] and not seen[-1]
    summary = check_memory("remember_color3", episodes=3, image_size=64, out_dir=tmp_path / "mem", progress=False)
    assert summary["cue_visible_before_decision"] == 1.0 and summary["decisive_frames_cue_visible_fraction"] == 0.0
    assert summary["expert_success"] == 1.0


@needs_suite
def test_evaluation_stops_at_the_suites_episode_length():
    from mindmap.stages.evaluate import evaluate
    from mindmap.variants import build_config
    cfg = build_config("remember_color3", preset="smoke", overrides=["task.image_size=64", "eval.max_steps=200"])
    (idle,) = evaluate(cfg, "idle", episodes=1, progress=False)
    assert (idle.success, idle.failure_reason, idle.steps) == (False, "timeout", 25)  # RememberColor3-VLA: 25
    (expert,) = evaluate(cfg, "expert", episodes=1, progress=False)
    assert expert.success and expert.steps <= 25


def test_without_the_extra_the_tasks_say_how_to_install_it(monkeypatch):
    from mindmap.tasks.mikasa import compat
    monkeypatch.setattr(compat, "_DONE", [])
    monkeypatch.setitem(sys.modules, "mikasa_robo_suite.vla.memory_envs", None)
    with pytest.raises(MissingDependencyError, match="bash tools/setup_mikasa.sh"):
        compat.import_suite()

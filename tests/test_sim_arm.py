"""Arm tasks end to end: demo sets generated at smoke size reload with the schema; depth is metric,
camera matrices project known objects onto their segmented pixels; the executor reaches a pose;
a cold numba cache still gives correct depth (docs/platform.md)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow
ARM_TASKS = ("cube_stacking", "mug_in_drawer")


@pytest.fixture(scope="module", params=ARM_TASKS)
def demo_set(request, tmp_path_factory):
    from mindmap.stages.demos import generate_demos
    from mindmap.variants import build_config
    # smoke preset: 2 demos at 64 px; sparse periodic frames keep the test short (keypose frames stay)
    cfg = build_config(task=request.param, preset="smoke", overrides=["task.record_every=12"])
    out = tmp_path_factory.mktemp(request.param)
    return cfg, out, generate_demos(cfg, out, progress=False, workers=2)


def test_demo_set_reloads_with_schema(demo_set):
    from mindmap.data.demo_file import list_episodes, read_episode
    from mindmap.tasks import get_task
    cfg, out, paths = demo_set
    assert len(paths) == 2 and list_episodes(out) == sorted(paths)
    spec = get_task(cfg.task.name)
    for path in paths:
        ep = read_episode(path)
        t, s, k = ep.num_frames, cfg.task.image_size, ep.num_keyposes
        assert ep.success and ep.task == cfg.task.name and ep.num_eef == spec.num_eef == 1 and not ep.has_head
        for cam in (ep.ego, ep.external):
            assert cam.rgb.shape == (t, s, s, 3) and cam.rgb.dtype == np.uint8
            assert cam.depth.shape == (t, s, s) and cam.depth.dtype == np.float32
            # sky pixels get the far plane (hundreds of metres); corrupt buffers give NaN or 1e9-1e21
            assert np.isfinite(cam.depth).all() and (cam.depth > 0).all() and cam.depth.max() < 2000
            assert cam.intrinsics.shape == (t, 3, 3) and cam.cam_to_world.shape == (t, 4, 4)
            assert cam.robot_mask.dtype == bool and cam.cue_mask.shape == (t, s, s)
            np.testing.assert_allclose(cam.cam_to_world[:, 3], np.tile([0, 0, 0, 1.0], (t, 1)))
        assert ep.ego.robot_mask.any(), "the wrist camera sees the fingers"
        assert ep.eef_pos.shape == (t, 1, 3) and ep.eef_quat.shape == (t, 1, 4) and ep.closedness.shape == (t, 1)
        np.testing.assert_allclose(np.linalg.norm(ep.eef_quat, axis=-1), 1.0, atol=1e-4)
        assert (np.diff(ep.step) > 0).all(), "frames in time order"
        assert ep.step[-1] <= cfg.task.max_steps
        assert ep.reached_frame[0] == 0 and (np.diff(ep.reached_frame) > 0).all()
        assert ep.kp_pos.shape == (k, 1, 3) and ep.kp_closedness.shape == (k, 1) and ep.kp_head_yaw.shape == (k,)
        np.testing.assert_allclose(ep.kp_pos[0], ep.eef_pos[0], atol=1e-6)  # keypose 0 = initial state
        periodic = ep.step % cfg.task.record_every == 0
        assert periodic.sum() + k - 1 >= t, "every frame is periodic or a keypose frame"
        # reached keyposes: the state at the reached frame is within 2 cm of the commanded target
        near = np.linalg.norm(ep.eef_pos[ep.reached_frame, 0] - ep.kp_pos[:, 0], axis=-1) < 0.02
        assert near.mean() > 0.8
        assert ep.ego.cue_mask.any(axis=(1, 2))[:ep.reached_frame[1] + 1].any(), "cue seen at the look pose"


def test_resume_does_not_redo(demo_set):
    from mindmap.stages.demos import generate_demos
    cfg, out, paths = demo_set
    stamps = [p.stat().st_mtime_ns for p in paths]
    again = generate_demos(cfg, out, progress=False)  # finished seeds: no simulator is even built
    assert again == paths and [p.stat().st_mtime_ns for p in again] == stamps


def test_two_workers_make_the_demos_one_process_makes(demo_set, tmp_path):
    """The fixture's demos came from two worker processes; one process records the same seeds, bit for bit."""
    from mindmap.data.demo_file import episode_differences, list_episodes, read_episode
    from mindmap.stages.demos import generate_demos
    cfg, out, paths = demo_set
    if cfg.task.name != "mug_in_drawer":
        pytest.skip("one task is enough: the demo loop is the same for all")
    again = generate_demos(cfg, tmp_path, progress=False, workers=1)
    assert [p.name for p in again] == [p.name for p in paths] and list_episodes(tmp_path) == again
    for mine, theirs in zip(again, paths):
        assert episode_differences(read_episode(mine), read_episode(theirs)) == [], mine.name


def _project(frame, point):
    """World point -> (row, col, z) with the frame's OpenCV intrinsics/extrinsics."""
    cam = np.linalg.inv(frame.cam_to_world) @ np.append(point, 1.0)
    uvw = frame.intrinsics @ cam[:3]
    return int(round(uvw[1] / uvw[2] - 0.5)), int(round(uvw[0] / uvw[2] - 0.5)), cam[2]


@pytest.fixture(scope="module")
def cube_env():
    from mindmap.config import TaskConfig
    from mindmap.tasks import get_task
    env = get_task("cube_stacking").make_env(TaskConfig(name="cube_stacking", image_size=128))
    env.reset(5)
    yield env
    env.close()


def test_projection_depth_and_masks(cube_env):
    """The red cube (the cue at the start) projects onto cue pixels; depth there is its metric distance."""
    from mindmap.tasks.arm.cube_stacking import HALF
    from mindmap.tasks.arm.expert import PickPlaceExpert
    from mindmap.tasks.arm.panda import TABLE_TOP, yaw_down_quat
    from mindmap.tasks.executor import execute_keypose
    env = cube_env
    red = env.cube_pos("red")
    look = PickPlaceExpert.kp([red[0], red[1] + 0.05, TABLE_TOP + 0.35], yaw_down_quat(0.0), 0.0)
    execute_keypose(env, look, 60)
    for frame in (env.render_external(), env.render_ego()):
        r, c, z = _project(frame, red + [0, 0, HALF])  # centre of the top face: visible from above
        assert 0 <= r < 128 and 0 <= c < 128
        assert frame.cue_mask[r, c], "segmentation agrees with the projected cube"
        assert not frame.robot_mask[r, c]
        assert abs(frame.depth[r, c] - z) < 0.01, (frame.depth[r, c], z)  # metric z-depth
        assert frame.cue_mask.sum() > 10 and np.isfinite(frame.depth).all()
    # the image is upright: the table (below the camera's optical centre) fills the lower rows
    ext = env.render_external()
    table_row = _project(ext, np.array([0.3, 0.0, TABLE_TOP]))[0]
    assert table_row > _project(ext, np.array([0.3, 0.0, TABLE_TOP + 0.5]))[0]


def test_executor_reaches_commanded_pose(cube_env):
    from mindmap.geometry import angle_between_deg
    from mindmap.tasks.api import Keypose
    from mindmap.tasks.arm.panda import yaw_down_quat
    from mindmap.tasks.executor import execute_keypose
    env = cube_env
    start = env.robot_state()
    target = Keypose(pos=start.pos + [0.06, -0.05, 0.04], quat=yaw_down_quat(np.radians(20))[None],
                     closedness=np.array([1.0]))
    used = execute_keypose(env, target, timeout=40)
    state = env.robot_state()
    assert used < 40 and env.reached(target)
    assert np.linalg.norm(state.pos[0] - target.pos[0]) <= 1e-3
    assert angle_between_deg(state.quat[0], target.quat[0]) <= 1.0
    assert state.closedness[0] == 1.0
    assert execute_keypose(env, target, timeout=40) == 0  # already there: no steps


def test_failure_reasons_tell_never_picked_from_dropped(cube_env):
    """An untouched scene is "not_picked"; a cube moved elsewhere and let go is "dropped_object"."""
    from mindmap.tasks.arm.cube_stacking import HALF
    from mindmap.tasks.arm.panda import TABLE_TOP
    env = cube_env
    env.reset(7)
    assert env.failure_reason() == "not_picked"
    spawn = env.cube_pos("green")
    env.set_free_pose(env.cubes["green"], [spawn[0] + 0.06, spawn[1], TABLE_TOP + HALF + 0.001], [1.0, 0, 0, 0])
    env.sim.forward()
    assert env.failure_reason() == "dropped_object"


def test_spawn_order_swaps_cubes_in_the_same_scene(cube_env):
    """spawn_order permutes which cube takes which sampled pose: the same seed, red and green exchanged."""
    env = cube_env
    env.reset(3)
    normal = {c: env.cube_pos(c) for c in ("red", "green", "blue")}
    env.spawn_order = ("green", "red", "blue")
    try:
        env.reset(3)
        swapped = {c: env.cube_pos(c) for c in ("red", "green", "blue")}
        assert np.allclose(env.spawn_xy["green"], normal["red"][:2], atol=1e-3)
    finally:
        del env.spawn_order  # back to the class's order for the other tests
    np.testing.assert_allclose(swapped["green"], normal["red"], atol=1e-3)
    np.testing.assert_allclose(swapped["red"], normal["green"], atol=1e-3)
    np.testing.assert_allclose(swapped["blue"], normal["blue"], atol=1e-3)


COLD_SCRIPT = r"""
import json, numpy as np
from mindmap.config import TaskConfig
from mindmap.tasks import get_task
env = get_task("cube_stacking").make_env(TaskConfig(name="cube_stacking", image_size=64))
env.reset(1)
out = {}
for name, frame in (("ego", env.render_ego()), ("external", env.render_external())):
    p = env.cube_pos("red") + [0, 0, 0.025]
    cam = np.linalg.inv(frame.cam_to_world) @ np.append(p, 1.0)
    uvw = frame.intrinsics @ cam[:3]
    r, c = int(uvw[1] / uvw[2]), int(uvw[0] / uvw[2])
    out[name] = dict(finite=bool(np.isfinite(frame.depth).all()), dmin=float(frame.depth.min()),
                     dmax=float(frame.depth.max()), rgb_mean=float(frame.rgb.mean()),
                     err=float(abs(frame.depth[r, c] - cam[2])) if 0 <= r < 64 and 0 <= c < 64 else None)
print("RESULT" + json.dumps(out))
"""


def test_cold_numba_cache_depth_is_correct(tmp_path):
    """A fresh numba cache (as on a new CI machine) must not corrupt depth/RGB (docs/platform.md)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"), MUJOCO_GL="egl")
    env.pop("NUMBA_DISABLE_JIT", None)
    proc = subprocess.run([sys.executable, "-c", COLD_SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert any((tmp_path / "numba_cache").rglob("*.nbi")), "numba really compiled into the empty cache"
    res = json.loads(proc.stdout.split("RESULT", 1)[1])
    for name, r in res.items():
        assert r["finite"] and 0.01 < r["dmin"] and r["dmax"] < 2000, (name, r)
        assert 5 < r["rgb_mean"] < 250, (name, r)
    assert res["external"]["err"] is not None and res["external"]["err"] < 0.02, res


def test_yaw_from_quat_is_the_x_axis_heading_upright_or_upside_down():
    from scipy.spatial.transform import Rotation

    from mindmap.geometry import quat_wxyz_from_mat, yaw_from_quat_wxyz
    for yaw in (0.0, 0.5, -2.0):
        upright = Rotation.from_euler("z", yaw).as_matrix()
        top_down = upright @ Rotation.from_euler("x", np.pi).as_matrix()  # a hand pointing down, as at a grasp
        for mat in (upright, top_down):
            assert yaw_from_quat_wxyz(quat_wxyz_from_mat(mat)) == pytest.approx(yaw, abs=1e-9)

"""Demo-file schema: a synthetic episode round-trips through HDF5 with the documented names and dtypes."""
import h5py
import numpy as np
import pytest

from mindmap.data.demo_file import (CAMERA_FIELDS, SCHEMA_VERSION, CameraSeries, Episode, episode_differences,
                                    episode_filename, list_episodes, read_episode, read_seed, write_episode)


def _camera(t, h, rng):
    return CameraSeries(rgb=rng.integers(0, 255, (t, h, h, 3), dtype=np.uint8),
                        depth=rng.uniform(0.1, 2.0, (t, h, h)).astype(np.float32),
                        intrinsics=np.tile(np.eye(3), (t, 1, 1)), cam_to_world=np.tile(np.eye(4), (t, 1, 1)),
                        robot_mask=rng.random((t, h, h)) > 0.5, cue_mask=rng.random((t, h, h)) > 0.9)


def _episode(seed=3, t=5, k=3, e=2, h=8):
    rng = np.random.default_rng(seed)
    quat = np.zeros((t, e, 4), np.float32)
    quat[..., 0] = 1
    return Episode(task="drill_in_box", seed=seed, success=True, num_eef=e, has_head=True,
                   ego=_camera(t, h, rng), external=_camera(t, h, rng),
                   eef_pos=rng.normal(size=(t, e, 3)).astype(np.float32), eef_quat=quat,
                   closedness=rng.random((t, e)).astype(np.float32), head_yaw=rng.random(t).astype(np.float32),
                   step=np.arange(t, dtype=np.int64) * 2, kp_pos=rng.normal(size=(k, e, 3)).astype(np.float32),
                   kp_quat=quat[:k], kp_closedness=np.zeros((k, e), np.float32),
                   kp_head_yaw=np.zeros(k, np.float32), reached_frame=np.array([0, 2, 4]),
                   kp_phase=["start", "look", "grasp"])


def test_round_trip_and_schema(tmp_path):
    ep = _episode()
    path = write_episode(tmp_path / episode_filename(ep.seed), ep)
    assert not list(tmp_path.glob("*.tmp")), "atomic write leaves no temporary file"
    back = read_episode(path)
    for name in CAMERA_FIELDS:
        np.testing.assert_array_equal(getattr(back.ego, name), getattr(ep.ego, name))
        np.testing.assert_array_equal(getattr(back.external, name), getattr(ep.external, name))
    np.testing.assert_array_equal(back.reached_frame, ep.reached_frame)
    np.testing.assert_allclose(back.eef_pos, ep.eef_pos)
    assert (back.task, back.seed, back.success, back.num_eef, back.has_head) == ("drill_in_box", 3, True, 2, True)
    assert back.kp_phase == ep.kp_phase
    with h5py.File(path) as f:  # the exact names the dataset builder reads
        assert dict(f.attrs)["schema_version"] == SCHEMA_VERSION
        assert set(f.attrs) >= {"task", "seed", "success", "num_eef", "has_head", "schema_version"}
        for cam in ("ego", "external"):
            assert set(f[cam]) == set(CAMERA_FIELDS)
        assert f["ego/rgb"].dtype == np.uint8 and f["ego/depth"].dtype == np.float32
        assert f["ego/intrinsics"].dtype == np.float64 and f["ego/robot_mask"].dtype == bool
        assert set(f["state"]) == {"eef_pos", "eef_quat", "closedness", "head_yaw", "step"}
        assert set(f["keyposes"]) >= {"eef_pos", "eef_quat", "closedness", "head_yaw", "reached_frame"}
        assert f["state/eef_quat"].shape == (5, 2, 4) and f["keyposes/eef_pos"].shape == (3, 2, 3)


def test_list_episodes_sorted_and_skips_tmp(tmp_path):
    for seed in (12, 3, 7):
        write_episode(tmp_path / episode_filename(seed), _episode(seed))
    (tmp_path / (episode_filename(99) + ".tmp")).write_bytes(b"partial")
    assert [read_episode(p).seed for p in list_episodes(tmp_path)] == [3, 7, 12]


def test_rejects_other_schema_version(tmp_path):
    path = write_episode(tmp_path / "episode_0000001.h5", _episode(1))
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(ValueError, match="schema_version"):
        read_episode(path)


def test_demos_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    from mindmap.demos import main
    out = tmp_path / "demos"
    assert main(["--task", "cube_stacks", "--num", "1", "--out", str(out)]) == 2
    assert main(["--task", "cube_stacking", "--out", str(out), "--set", "task.image_siz=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)
    assert not out.exists()


def test_read_seed_is_the_episodes_seed(tmp_path):
    ep = _episode(seed=42)
    write_episode(tmp_path / "renamed.h5", ep)  # the attribute counts, not the file name
    assert read_seed(tmp_path / "renamed.h5") == read_episode(tmp_path / "renamed.h5").seed == ep.seed


def test_episode_differences_names_each_changed_field(tmp_path):
    ep = _episode()
    same = read_episode(write_episode(tmp_path / "a.h5", ep))
    assert episode_differences(ep, same) == []
    same.ego.depth[2, 3, 4] += 0.001  # one pixel
    same.kp_phase[1] = "reach"
    assert episode_differences(ep, same) == ["ego.depth", "kp_phase"]
    no_external = _episode()
    no_external.external = None
    assert "external" in episode_differences(ep, no_external)

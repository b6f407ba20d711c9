"""Dataset builder on analytic demos: shapes, masks, no leakage from the future, cache reuse and
rebuild, and back-projection that puts an object's feature pixels where the object is."""
from dataclasses import replace

import numpy as np
import pytest
from fixtures.synthetic_scene import Box, Scene, intrinsics_matrix, look_at, render

from mindmap.cache import stage_hash
from mindmap.config import ConfigError
from mindmap.data.dataset import KeyposeDataset, load_meta
from mindmap.data.demo_file import CameraSeries, Episode, episode_filename, read_episode, write_episode
from mindmap.data.tokens import history_indices
from mindmap.stages.dataset import build_dataset, is_complete
from mindmap.variants import build_config

TABLE_Z = 0.8
RED_BOX = Box((0.05, 0.05, TABLE_Z), (0.13, 0.13, TABLE_Z + 0.08))
SIZE = 64


def synthetic_episode(seed: int, box: Box = RED_BOX, frames: int = 10, moved_after: int | None = None) -> Episode:
    """A camera orbiting a table with one red box; from frame `moved_after` on, the box jumps away."""
    K = intrinsics_matrix(SIZE, SIZE, 60.0)
    rgb, depth, poses = [], [], []
    for t in range(frames):
        b = box if moved_after is None or t < moved_after else Box((-0.3, -0.3, TABLE_Z), (-0.22, -0.22, TABLE_Z + 0.08))
        a = np.deg2rad(-30 + 60 * t / (frames - 1))
        pose = look_at((0.6 * np.cos(a), 0.6 * np.sin(a), TABLE_Z + 0.5), (0.0, 0.0, TABLE_Z))
        d, ids, _ = render(Scene(plane_z=TABLE_Z, boxes=(b,)), K, pose, SIZE, SIZE)
        colour = np.where((ids == 1)[..., None], [230, 20, 20], [128, 128, 128]).astype(np.uint8)
        rgb.append(colour), depth.append(d), poses.append(pose)
    zeros = np.zeros((frames, SIZE, SIZE), bool)
    ego = CameraSeries(rgb=np.stack(rgb), depth=np.stack(depth), intrinsics=np.repeat(K[None], frames, 0),
                       cam_to_world=np.stack(poses), robot_mask=zeros, cue_mask=np.stack([r[..., 0] > 200 for r in rgb]))
    reached = np.array([0, 3, 6, 9])
    kp_pos = np.array([[[0.0, 0.0, 1.1 + 0.01 * k]] for k in range(4)], np.float32)
    quat = np.tile(np.array([0.0, 1.0, 0.0, 0.0], np.float32), (4, 1, 1))
    return Episode(task="cube_stacking", seed=seed, success=True, num_eef=1, has_head=False, ego=ego, external=ego,
                   eef_pos=np.zeros((frames, 1, 3), np.float32), eef_quat=np.tile(quat[:1], (frames, 1, 1)),
                   closedness=np.zeros((frames, 1), np.float32), head_yaw=np.zeros(frames, np.float32),
                   step=np.arange(frames) * 2, kp_pos=kp_pos, kp_quat=quat,
                   kp_closedness=np.array([[0], [1], [1], [0]], np.float32), kp_head_yaw=np.zeros(4, np.float32),
                   reached_frame=reached)


def config(**sets):
    overrides = ["features.extractor=rgb", "features.input_size=56", "reconstruction.num_vertices=256",
                 "reconstruction.sample_stride=1"] + [f"{k}={v}" for k, v in sets.items()]
    return build_config("cube_stacking", "mindmap", preset="smoke", overrides=overrides)


@pytest.fixture()
def demos(tmp_path):
    for seed in (0, 1):
        write_episode(tmp_path / "demos" / episode_filename(seed), synthetic_episode(seed))
    return tmp_path / "demos"


def test_history_indices_pad_and_target():
    reached = np.array([0, 3, 6, 9])
    assert history_indices(reached, 0, 3)[0].tolist() == [0, 0, 0] and history_indices(reached, 0, 3)[1] == 1
    assert history_indices(reached, 7, 3)[0].tolist() == [0, 1, 2] and history_indices(reached, 7, 3)[1] == 3
    assert history_indices(reached, 9, 3) is None  # nothing left to predict after the last keypose


def test_shapes_masks_and_targets(demos, tmp_path):
    cfg = config()
    out = build_dataset(cfg, demos, tmp_path / "ds", progress=False)
    meta = load_meta(out)
    assert meta["feature_dim"] == 3 and meta["num_samples"] == 2 * 9 and meta["episodes"] == [0, 1]
    data = KeyposeDataset(out, "all")
    item = data[0]
    assert item["rgbd_xyz"].shape == (16, 3) and item["rgbd_feat"].shape == (16, 3) and item["rgbd_mask"].dtype.is_floating_point is False
    assert item["mesh_xyz"].shape == (256, 3) and item["mesh_mask"].shape == (256,)
    assert item["history_pos"].shape == (3, 1, 3) and item["history_rot6d"].shape == (3, 1, 6)
    assert item["target_pos"].shape == (1, 3) and item["target_closedness"].shape == (1,)
    assert "ext_xyz" not in item  # only the privileged variant stores the external camera
    assert item["mesh_mask"].sum() > 100 and item["rgbd_mask"].all()
    # frame 4 lies between keyposes 1 (frame 3) and 2 (frame 6): target is keypose 2
    ep = read_episode(demos / episode_filename(0))
    sample4 = data[4]
    np.testing.assert_allclose(sample4["target_pos"].numpy(), ep.kp_pos[2], atol=1e-6)
    np.testing.assert_allclose(sample4["history_pos"][-1].numpy(), ep.kp_pos[1], atol=1e-6)
    # invalid tokens carry no data
    assert not data.arrays["mesh_xyz"][~data.arrays["mesh_mask"]].any()
    train, val = KeyposeDataset(out, "train", 0.5), KeyposeDataset(out, "val", 0.5)
    assert train.episodes == [0] and val.episodes == [1] and len(train) + len(val) == len(data)


def test_stride_keeps_the_frames_decisions_are_made_on(tmp_path):
    """With a stride, the frames on which keyposes are reached (3: odd) are the states a closed-loop
    policy decides in; keep_decision_frames adds them to the every-other-frame samples."""
    write_episode(tmp_path / "demos" / episode_filename(0), synthetic_episode(0))
    frames = {}
    for keep in (False, True):
        cfg = config(**{"reconstruction.sample_stride": 2, "reconstruction.keep_decision_frames": keep})
        out = build_dataset(cfg, tmp_path / "demos", tmp_path / f"ds_{keep}", progress=False)
        frames[keep] = KeyposeDataset(out, "all").arrays["frame"].tolist()
    assert frames[False] == [0, 2, 4, 6, 8]  # frame 3, where keypose 1 was reached, is skipped
    assert frames[True] == [0, 2, 3, 4, 6, 8]  # 9 ends the last keypose: nothing left to predict
    base = config(**{"reconstruction.sample_stride": 2})
    assert stage_hash(base, "dataset") != stage_hash(
        config(**{"reconstruction.sample_stride": 2, "reconstruction.keep_decision_frames": True}), "dataset")


def test_no_leakage_from_the_future(tmp_path):
    """Changing what happens after frame 5 must not change any sample at or before frame 5."""
    for name, moved in (("a", None), ("b", 6)):
        write_episode(tmp_path / name / episode_filename(0), synthetic_episode(0, moved_after=moved))
    cfg = config()
    a = KeyposeDataset(build_dataset(cfg, tmp_path / "a", tmp_path / "ds_a", progress=False), "all")
    b = KeyposeDataset(build_dataset(cfg, tmp_path / "b", tmp_path / "ds_b", progress=False), "all")
    frames = a.arrays["frame"]
    past, future = frames <= 5, frames > 5
    for key in ("mesh_xyz", "mesh_feat", "rgbd_xyz", "rgbd_feat"):
        np.testing.assert_array_equal(a.arrays[key][past], b.arrays[key][past])
    for key in ("mesh_xyz", "mesh_feat", "rgbd_feat"):  # the test can fail: the future does change
        assert not np.array_equal(a.arrays[key][future], b.arrays[key][future])


def test_parallel_build_matches_one_process(demos, tmp_path, monkeypatch):
    """Two worker processes fit the same PCA and write the same samples as one: an episode's numerics do not
    depend on its process."""
    cfg = config(**{"features.extractor": "dinov2_vits14", "features.dim": 4})
    one_dir = build_dataset(cfg, demos, tmp_path / "one", progress=False, workers=1)
    two_dir = build_dataset(cfg, demos, tmp_path / "two", progress=False, workers=2)
    one, two = KeyposeDataset(one_dir, "all"), KeyposeDataset(two_dir, "all")
    assert load_meta(two_dir)["workers"] == 2 and load_meta(two_dir)["episodes"] == [0, 1]
    assert (one_dir / "pca.npz").read_bytes() == (two_dir / "pca.npz").read_bytes()
    assert one.arrays.keys() == two.arrays.keys()
    for key in one.arrays:
        np.testing.assert_array_equal(one.arrays[key], two.arrays[key], err_msg=key)
    monkeypatch.setenv("MINDMAP_WORKERS", "two")
    with pytest.raises(ConfigError, match="MINDMAP_WORKERS"):
        build_dataset(cfg, demos, tmp_path / "three", progress=False)
    assert not list(tmp_path.glob("three*"))


def test_cache_reuse_and_rebuild_after_corruption(demos, tmp_path):
    cfg = config()
    out = build_dataset(cfg, demos, tmp_path / "ds", progress=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert build_dataset(cfg, demos, out, progress=False) == out
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps  # a no-op
    victim = out / "episode_0000001.npz"
    victim.write_bytes(victim.read_bytes()[:100])  # a truncated file
    assert not is_complete(out)
    build_dataset(cfg, demos, out, progress=False)
    assert is_complete(out) and len(KeyposeDataset(out, "all")) == 18


def test_partial_build_resumes(demos, tmp_path):
    cfg = config()
    out = build_dataset(cfg, demos, tmp_path / "ds", progress=False)
    kept = (out / "episode_0000000.npz").read_bytes()
    # simulate a kill after episode 0 was written: only the partial directory with one episode remains
    partial = tmp_path / "ds.partial"
    partial.mkdir()
    (partial / "episode_0000000.npz").write_bytes(kept)
    for p in list(out.iterdir()):
        p.unlink()
    out.rmdir()
    build_dataset(cfg, demos, tmp_path / "ds", progress=False)
    assert (out / "episode_0000000.npz").read_bytes() == kept and is_complete(out)


def test_backprojection_puts_red_pixels_on_the_box(demos, tmp_path):
    # a 16 x 16 feature grid (4 image pixels per feature pixel), so whole feature pixels lie on the box
    out = build_dataset(config(**{"features.input_size": 224}), demos, tmp_path / "ds", progress=False)
    data = KeyposeDataset(out, "all")
    for stream in ("rgbd", "mesh"):
        xyz = data.arrays[f"{stream}_xyz"].astype(np.float32).reshape(-1, 3)
        feat = data.arrays[f"{stream}_feat"].astype(np.float32).reshape(-1, 3)
        mask = data.arrays[f"{stream}_mask"].reshape(-1)
        red = mask & (feat[:, 0] > 0.85) & (feat[:, 1] < 0.15)
        assert red.sum() >= 5, (stream, red.sum())
        distance = Scene(plane_z=None, boxes=(RED_BOX,)).distance(xyz[red].astype(np.float64))
        assert np.all(distance < 0.02), (stream, distance.max())  # within 2 voxels of the box surface
        assert np.all(np.abs(xyz[red].mean(0)[:2] - 0.09) < 0.04)


def test_external_camera_tokens_and_pca(demos, tmp_path):
    cfg = replace(config(), model=replace(config().model, external_camera=True))
    data = KeyposeDataset(build_dataset(cfg, demos, tmp_path / "ds", progress=False), "all")
    assert data[0]["ext_xyz"].shape == (16, 3)
    pca_cfg = config(**{"features.extractor": "dinov2_vits14", "features.dim": 4})
    out = build_dataset(pca_cfg, demos, tmp_path / "ds_pca", progress=False)
    assert (out / "pca.npz").is_file() and load_meta(out)["feature_dim"] == 4
    assert KeyposeDataset(out, "all")[0]["mesh_feat"].shape == (256, 4)


def test_robot_cells_follow_the_token_order():
    from mindmap.data.tokens import robot_cells
    mask = np.zeros((128, 128), bool)
    mask[0, 0] = mask[64, 20] = mask[127, 127] = True  # 128 / 9 = 14.2 pixels per cell
    assert np.flatnonzero(robot_cells(mask, 9, 9)).tolist() == [0, 4 * 9 + 1, 80]


def test_cell_share_is_the_covered_fraction_of_each_cell():
    from mindmap.data.tokens import cell_share
    mask = np.zeros((10, 10), bool)
    mask[:5, :5] = True       # cell (0, 0) of a 2 x 2 grid exactly
    mask[5:, 5] = True        # one column of cell (1, 1)'s five
    assert np.allclose(cell_share(mask, 2, 2), [[1.0, 0.0], [0.0, 0.2]])
    uneven = np.ones((7, 7), bool)  # cells of 3 and 4 pixels (floored edges) are each full
    assert np.allclose(cell_share(uneven, 2, 2), 1.0)


def test_external_tokens_without_the_robot(tmp_path):
    """model.external_without_robot masks exactly the external tokens whose cell shows the robot."""
    from mindmap.data.tokens import robot_cells
    ep = synthetic_episode(0)
    external = replace(ep.external, robot_mask=ep.external.cue_mask)  # the red box plays the robot
    write_episode(tmp_path / "demos" / episode_filename(0), replace(ep, external=external))
    masks = {}
    for flag in (False, True):
        cfg = replace(config(), model=replace(config().model, external_camera=True, external_without_robot=flag))
        data = KeyposeDataset(build_dataset(cfg, tmp_path / "demos", tmp_path / f"ds{flag}", progress=False), "all")
        masks[flag] = data.arrays["ext_mask"]
    robot = np.stack([robot_cells(ep.ego.cue_mask[int(t)], 4, 4) for t in data.arrays["frame"]])
    assert (masks[False] & robot).any()  # the box is in view and valid without the flag
    assert not (masks[True] & robot).any() and np.array_equal(masks[True], masks[False] & ~robot)


def test_append_colour_adds_each_cells_mean_colour_to_every_stream(tmp_path):
    """features.append_colour: the ego and map tokens carry the same features plus three channels, the ego cell's
    centred mean RGB x COLOUR_SCALE; the default leaves the dataset's hash and features as they were."""
    from mindmap.cache import stage_dir
    from mindmap.data.tokens import COLOUR_SCALE
    ep = synthetic_episode(0)
    write_episode(tmp_path / "demos" / episode_filename(0), ep)
    plain, coloured = config(), config(**{"features.append_colour": "true"})
    assert stage_dir(plain, tmp_path, "dataset") == stage_dir(config(**{"features.append_colour": "false"}),
                                                              tmp_path, "dataset") != stage_dir(coloured, tmp_path, "dataset")
    dirs = {flag: build_dataset(cfg, tmp_path / "demos", tmp_path / f"ds{flag}", progress=False)
            for flag, cfg in ((False, plain), (True, coloured))}
    assert load_meta(dirs[True])["feature_dim"] == load_meta(dirs[False])["feature_dim"] + 3
    a, b = (KeyposeDataset(dirs[flag], "all").arrays for flag in (False, True))
    assert np.array_equal(b["rgbd_feat"][..., :-3], a["rgbd_feat"]) and b["mesh_feat"].shape[-1] == a["mesh_feat"].shape[-1] + 3
    h = 56 // 14
    frame = ep.ego.rgb[int(b["frame"][0])].astype(np.float64) / 255  # SIZE x SIZE, SIZE a multiple of h
    cells = frame.reshape(h, SIZE // h, h, SIZE // h, 3).mean(axis=(1, 3)).reshape(h * h, 3)
    np.testing.assert_allclose(b["rgbd_feat"][0, :, -3:], COLOUR_SCALE * (cells - 0.5), atol=1e-3)


def test_external_grid_scale_refines_only_the_external_grid(tmp_path):
    """model.external_grid_scale=2 gives 4x the external tokens of the same image, each 2x2 block averaging to the
    coarse cell (patch-mean colour is linear), and leaves the ego tokens as they were."""
    write_episode(tmp_path / "demos" / episode_filename(0), synthetic_episode(0))
    arrays = {}
    for scale in (1, 2):
        cfg = config(**{"model.external_camera": "true", "model.external_grid_scale": str(scale)})
        arrays[scale] = KeyposeDataset(build_dataset(cfg, tmp_path / "demos", tmp_path / f"ds{scale}",
                                                     progress=False), "all").arrays
    coarse, fine = arrays[1]["ext_feat"], arrays[2]["ext_feat"]
    n, h = len(coarse), 56 // 14
    assert fine.shape[1] == 4 * coarse.shape[1] == 4 * h * h
    blocks = fine.reshape(n, h, 2, h, 2, -1).mean(axis=(2, 4)).reshape(n, h * h, -1)
    assert np.abs(blocks - coarse).max() < 0.05 * np.abs(coarse).max()
    assert np.array_equal(arrays[1]["rgbd_feat"], arrays[2]["rgbd_feat"])
    with pytest.raises(ConfigError, match="external_grid_scale"):
        build_dataset(config(**{"model.external_camera": "true", "model.external_grid_scale": "0"}),
                      tmp_path / "demos", tmp_path / "ds0", progress=False)
    assert not (tmp_path / "ds0").exists()

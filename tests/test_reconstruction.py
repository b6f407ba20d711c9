"""FeatureTSDF against analytic scenes (a plane; a box on a plane) ray-cast to depth in numpy."""
from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d
import pytest
from fixtures.synthetic_scene import Box, Scene, intrinsics_matrix, look_at, orbit_poses, render, tabletop_scene

from mindmap.config import ReconstructionConfig
from mindmap.reconstruction import FeatureTSDF, sample_vertices

SIZE = 64                      # image H = W in pixels
VOXEL = 0.01
K = intrinsics_matrix(SIZE, SIZE, fovy_deg=45.0)
PLANE = Scene(plane_z=0.0)
BOX_ON_PLANE = Scene(plane_z=0.0, boxes=(Box((-0.06, -0.05, 0.0), (0.06, 0.07, 0.10)),))
POSES = [look_at((0.45 * np.cos(a), 0.45 * np.sin(a), 0.45), (0.0, 0.0, 0.0))
         for a in np.deg2rad([-40.0, 0.0, 40.0])]


def _cfg(**overrides) -> ReconstructionConfig:
    return dataclasses.replace(ReconstructionConfig(), **overrides)


def _rgb(ids: np.ndarray) -> np.ndarray:
    return np.stack([(ids * 70 + 60) % 256] * 3, axis=-1).astype(np.uint8)


def _const(value, dim: int = 4, size: int = SIZE) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, np.float32), (size, size, dim)).copy()


def _integrate(recon, scene, pose, features, **kw):
    depth, ids, _ = render(scene, K, pose, SIZE, SIZE)
    recon.integrate(depth, _rgb(ids), features, K, pose, **kw)
    return depth


def _project(points: np.ndarray, pose: np.ndarray):
    """World points (N,3) -> pixel (u, v) and camera z for the test camera at `pose`."""
    cam = (points - pose[:3, 3]) @ pose[:3, :3]
    z = cam[:, 2]
    return K[0, 0] * cam[:, 0] / z + K[0, 2], K[1, 1] * cam[:, 1] / z + K[1, 2], z


def _inside(u, v, z, margin: float) -> np.ndarray:
    return (z > 0) & (u >= margin) & (u <= SIZE - 1 - margin) & (v >= margin) & (v <= SIZE - 1 - margin)


def _seen_clearly(verts: np.ndarray, pose: np.ndarray, depth: np.ndarray, radius=2, tol=0.03):
    """Vertices whose projection lies well inside the image with every depth pixel within
    `radius` px at the vertex's own depth (+-tol metres): unoccluded, away from depth edges."""
    u, v, z = _project(verts, pose)
    idx = np.flatnonzero(_inside(u, v, z, margin=radius + 1))
    ui, vi = np.rint(u[idx]).astype(int), np.rint(v[idx]).astype(int)
    window = np.stack([depth[vi + dv, ui + du] for dv in range(-radius, radius + 1)
                       for du in range(-radius, radius + 1)], axis=1)
    seen = np.zeros(len(verts), bool)
    seen[idx] = (np.abs(window - z[idx, None]) < tol).all(axis=1)
    return seen


def _nearest_distance(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64))))
    return np.array([np.sqrt(tree.search_knn_vector_3d(q, 1)[2][0]) for q in queries])


# ---------------------------------------------------------------- geometry

@pytest.mark.parametrize("scene", [PLANE, BOX_ON_PLANE], ids=["plane", "box_on_plane"])
def test_vertices_lie_on_the_true_surface_and_cover_it(scene):
    recon = FeatureTSDF(_cfg(), feature_dim=4)
    for pose in POSES:
        _integrate(recon, scene, pose, _const(1.0))
    verts, feats = recon.featurized_vertices()
    assert verts.dtype == np.float32 and feats.dtype == np.float32 and feats.shape == (len(verts), 4)
    assert len(verts) > 1000
    assert np.mean(scene.distance(verts) <= VOXEL / 2) >= 0.95
    # Coverage: true surface points seen well inside some image all have a vertex nearby.
    rng = np.random.default_rng(0)
    seen = []
    for pose in POSES:
        depth, _, points = render(scene, K, pose, SIZE, SIZE)
        inner = np.zeros_like(depth, bool)
        inner[4:-4, 4:-4] = depth[4:-4, 4:-4] > 0
        seen.append(points[inner])
    seen = np.concatenate(seen)
    queries = seen[rng.choice(len(seen), 400, replace=False)]
    assert np.mean(_nearest_distance(queries, verts) <= 1.5 * VOXEL) >= 0.99


# ---------------------------------------------------------------- feature semantics

def test_overwrite_keeps_last_observation_and_first_only_regions():
    first, last = [1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]
    recon = FeatureTSDF(_cfg(blend_alpha=1.0), feature_dim=4)
    _integrate(recon, PLANE, POSES[0], _const(first))
    _integrate(recon, PLANE, POSES[2], _const(last))
    verts, feats = recon.featurized_vertices()
    u, v, z = _project(verts, POSES[2])
    in_last = _inside(u, v, z, margin=3)
    out_last = ~_inside(u, v, z, margin=-3)          # well outside the last frame's image
    assert in_last.sum() > 200 and out_last.sum() > 200
    np.testing.assert_array_equal(feats[in_last], np.tile(last, (in_last.sum(), 1)))
    np.testing.assert_array_equal(feats[out_last], np.tile(first, (out_last.sum(), 1)))


@pytest.mark.parametrize("dtype,rtol", [("float32", 1e-5), ("float16", 4e-3)])
def test_blending_is_the_exact_exponential_filter(dtype, rtol):
    alpha, rng = 0.1, np.random.default_rng(1)
    measured = rng.uniform(-2.0, 2.0, size=(6, 4)).astype(np.float32)
    recon = FeatureTSDF(_cfg(blend_alpha=alpha, feature_dtype=dtype), feature_dim=4)
    poses = [POSES[1], POSES[0], POSES[2]] * 2
    expected = measured[0].astype(np.float64)
    for i, (pose, m) in enumerate(zip(poses, measured)):
        _integrate(recon, BOX_ON_PLANE, pose, _const(m))
        if i:
            expected = alpha * m + (1 - alpha) * expected
    verts, feats = recon.featurized_vertices()
    seen_by_all = np.ones(len(verts), bool)
    for pose in POSES:
        seen_by_all &= _seen_clearly(verts, pose, render(BOX_ON_PLANE, K, pose, SIZE, SIZE)[0])
    assert seen_by_all.sum() > 200
    np.testing.assert_allclose(feats[seen_by_all], np.tile(expected, (seen_by_all.sum(), 1)), rtol=rtol, atol=rtol)


def test_surfaces_occluded_later_keep_their_earlier_features():
    pose = look_at((0.0, -0.25, 0.5), (0.0, 0.0, 0.0))
    occluder = Scene(plane_z=0.0, boxes=(Box((-0.06, -0.06, 0.20), (0.06, 0.06, 0.23)),))
    recon = FeatureTSDF(_cfg(), feature_dim=4)
    _integrate(recon, PLANE, pose, _const(1.0))
    depth_later = _integrate(recon, occluder, pose, _const(2.0))
    verts, feats = recon.featurized_vertices()
    on_plane = np.abs(verts[:, 2]) < VOXEL
    u, v, z = _project(verts, pose)
    ok = _inside(u, v, z, margin=3) & on_plane
    # Hidden: every pixel within 2 px of the vertex's projection saw the occluder in the later frame.
    hidden = np.zeros(len(verts), bool)
    idx = np.flatnonzero(ok)
    ui, vi = np.rint(u[idx]).astype(int), np.rint(v[idx]).astype(int)
    window = np.stack([depth_later[vi + dv, ui + du] for dv in range(-2, 3) for du in range(-2, 3)], 1)
    hidden[idx] = (window < z[idx, None] - 0.1).all(axis=1)
    visible = np.zeros(len(verts), bool)
    visible[idx] = (np.abs(window - z[idx, None]) < 0.02).all(axis=1)
    assert hidden.sum() > 30 and visible.sum() > 200
    assert (feats[hidden] == 1.0).all()
    assert (feats[visible] == 2.0).all()
    on_occluder = np.abs(verts[:, 2] - 0.23) < VOXEL / 2
    assert on_occluder.sum() > 30 and (feats[on_occluder] == 2.0).all()


def test_low_resolution_features_are_read_by_nearest_neighbour():
    cells = 8                                  # an 8x8 feature image for a 64x64 depth image
    grid = np.arange(cells * cells, dtype=np.float32).reshape(cells, cells, 1)
    recon = FeatureTSDF(_cfg(), feature_dim=1)
    _integrate(recon, PLANE, POSES[1], grid)
    verts, feats = recon.featurized_vertices()
    u, v, z = _project(verts, POSES[1])
    step = SIZE / cells
    # Away from cell borders the vertex's own cell is unambiguous.
    fu, fv = (u + 0.5) / step, (v + 0.5) / step
    clear = _inside(u, v, z, 2) & (np.abs(fu - np.rint(fu)) > 0.25) & (np.abs(fv - np.rint(fv)) > 0.25)
    assert clear.sum() > 200
    expected = np.floor(fv[clear]) * cells + np.floor(fu[clear])
    assert np.mean(feats[clear, 0] == expected) > 0.98


def test_features_align_with_geometry_on_non_square_float64_frames():
    width, height = 96, 64
    k = intrinsics_matrix(width, height, fovy_deg=45.0)
    recon = FeatureTSDF(_cfg(), feature_dim=3)
    for a in (-0.5, 0.3):
        pose = look_at((0.5 * np.cos(a), 0.5 * np.sin(a), 0.45), (0.0, 0.0, 0.0))
        depth, _, points = render(BOX_ON_PLANE, k, pose, width, height)
        # Feature = the world point seen at that pixel: a vertex should carry (nearly) itself.
        recon.integrate(depth.astype(np.float64), np.zeros((height, width, 3), np.uint8),
                        points.astype(np.float32), k, pose)
    verts, feats = recon.featurized_vertices()
    error = np.linalg.norm(feats - verts, axis=1)
    assert len(verts) > 1000
    assert np.median(error) < VOXEL and np.percentile(error, 95) < 2.5 * VOXEL


def test_mask_and_workspace_limit_what_is_integrated_and_returned():
    mask = np.zeros((SIZE, SIZE), bool)
    mask[:, SIZE // 2:] = True
    recon = FeatureTSDF(_cfg(), feature_dim=4)
    _integrate(recon, PLANE, POSES[1], _const(1.0), mask=mask)
    verts, _ = recon.featurized_vertices()
    u, _, _ = _project(verts, POSES[1])
    assert len(verts) > 100 and (u > SIZE / 2 - 3).all()

    box = (-0.05, -0.05, -0.05, 0.05, 0.05, 0.05)
    cropped = FeatureTSDF(_cfg(crop_to_workspace=True), feature_dim=4, workspace=box)
    uncropped = FeatureTSDF(_cfg(crop_to_workspace=False), feature_dim=4, workspace=box)
    for recon in (cropped, uncropped):
        _integrate(recon, PLANE, POSES[1], _const(1.0))
    verts, _ = cropped.featurized_vertices()
    assert len(verts) > 50 and (np.abs(verts[:, :2]) <= 0.05 + 1e-6).all()
    assert len(uncropped.featurized_vertices()[0]) > 5 * len(verts)
    assert cropped.memory_bytes() < uncropped.memory_bytes()


def test_pixels_far_outside_the_workspace_are_not_integrated_and_vertices_inside_are_kept():
    """A table over a floor 0.75 m below: with a workspace around the table top the floor is never
    fused (marching cubes no longer walks it), while the vertices in the box stay on the surface."""
    scene, k = tabletop_scene(), intrinsics_matrix(96, 96, fovy_deg=60.0)
    box = (-0.45, -0.35, -0.05, 0.45, 0.35, 0.3)
    maps = {crop: FeatureTSDF(_cfg(crop_to_workspace=crop), feature_dim=4, workspace=box) for crop in (True, False)}
    for pose in orbit_poses(4, radius=0.9, height=0.7, sweep_deg=120.0, start_deg=-60.0):
        depth, ids, _ = render(scene, k, pose, 96, 96)
        for recon in maps.values():
            recon.integrate(depth, _rgb(ids), _const(1.0, size=96), k, pose)
    full = {crop: np.asarray(recon._volume.extract_triangle_mesh().vertices) for crop, recon in maps.items()}
    assert (full[False][:, 2] < -0.5).sum() > 1000 and (full[True][:, 2] < -0.5).sum() == 0  # the floor
    inside, _ = maps[True].featurized_vertices()
    reference, _ = maps[False].featurized_vertices()
    reference = reference[((reference >= box[:3]) & (reference <= box[3:])).all(axis=1)]
    assert len(inside) >= 0.97 * len(reference)
    on_surface = {name: np.mean(np.abs(scene.distance(v)) < 0.5 * VOXEL) for name, v in
                  (("skipped", inside), ("fused", reference))}
    assert on_surface["skipped"] >= on_surface["fused"] - 0.01 and on_surface["skipped"] > 0.9, on_surface


def test_reset_memory_and_save_ply(tmp_path):
    recon = FeatureTSDF(_cfg(), feature_dim=8)
    assert len(recon.featurized_vertices()[0]) == 0
    rng = np.random.default_rng(2)
    _integrate(recon, BOX_ON_PLANE, POSES[1], rng.standard_normal((SIZE, SIZE, 8)).astype(np.float32))
    verts, _ = recon.featurized_vertices()
    assert recon.memory_bytes() >= recon.num_feature_voxels * 8 * 2 > 0    # float16 rows
    for color in ("pca", "rgb"):
        path = tmp_path / f"{color}.ply"
        recon.save_ply(path, color=color)
        cloud = o3d.io.read_point_cloud(str(path))
        assert len(cloud.points) == len(verts) and cloud.has_colors()
    with pytest.raises(ValueError, match="color"):
        recon.save_ply(tmp_path / "x.ply", color="depth")
    recon.reset()
    assert len(recon.featurized_vertices()[0]) == 0 and recon.num_feature_voxels == 0


# ---------------------------------------------------------------- bad input

def _good():
    depth, ids, _ = render(PLANE, K, POSES[1], SIZE, SIZE)
    return dict(depth=depth, rgb=_rgb(ids), features=_const(1.0), intrinsics=K.copy(), cam_to_world=POSES[1].copy())


def _bad_cases():
    scaled = POSES[1].copy()
    scaled[:3, :3] *= 1.1
    nan_pose = POSES[1].copy()
    nan_pose[0, 3] = np.nan
    mirrored = POSES[1].copy()
    mirrored[:3, 0] *= -1
    no_focal = K.copy()
    no_focal[0, 0] = 0.0
    return [
        ("depth", dict(depth=np.zeros((SIZE, SIZE, 1), np.float32))),
        ("depth", dict(depth=np.zeros((SIZE, SIZE), np.int32))),
        ("rgb", dict(rgb=np.zeros((SIZE, SIZE - 1, 3), np.uint8))),
        ("rgb", dict(rgb=np.zeros((SIZE, SIZE, 3), np.float32))),
        ("features", dict(features=_const(1.0, dim=5))),
        ("features", dict(features=_const(1.0, size=SIZE + 1))),
        ("features", dict(features=np.ones((SIZE, SIZE, 4), np.int64))),
        ("intrinsics", dict(intrinsics=no_focal)),
        ("intrinsics", dict(intrinsics=np.eye(4))),
        ("cam_to_world", dict(cam_to_world=scaled)),
        ("cam_to_world", dict(cam_to_world=nan_pose)),
        ("cam_to_world", dict(cam_to_world=mirrored)),
        ("cam_to_world", dict(cam_to_world=np.eye(3))),
        ("mask", dict(mask=np.ones((SIZE, SIZE), np.uint8))),
    ]


@pytest.mark.parametrize("name,change", _bad_cases(), ids=[f"{n}-{i}" for i, (n, _) in enumerate(_bad_cases())])
def test_bad_inputs_raise_value_errors_naming_the_argument(name, change):
    recon = FeatureTSDF(_cfg(), feature_dim=4)
    with pytest.raises(ValueError, match=name):
        recon.integrate(**{**_good(), **change})
    assert recon.frames == 0


def test_bad_constructor_arguments_raise():
    with pytest.raises(ValueError, match="feature_dim"):
        FeatureTSDF(_cfg(), feature_dim=0)
    with pytest.raises(ValueError, match="workspace"):
        FeatureTSDF(_cfg(), feature_dim=4, workspace=(0, 0, 0, -1, 1, 1))
    with pytest.raises(ValueError, match="blend_alpha"):
        FeatureTSDF(_cfg(blend_alpha=0.0), feature_dim=4)


def test_invalid_depth_and_features_never_raise_nor_poison_the_map():
    recon = FeatureTSDF(_cfg(), feature_dim=4)
    good = _good()
    depth = good["depth"].copy()
    depth[::3, ::2] = np.nan
    depth[1::5] = np.inf
    depth[:, 5] = -np.inf
    depth[:, 7] = -1.0
    depth[:, 9] = 0.05                          # nearer than depth_min
    depth[:, 11] = 50.0                         # farther than depth_max
    features = good["features"].copy()
    features[10:20] = np.nan
    features[30:35, :, 1] = np.inf
    features[40:45] = 1e9                       # overflows float16
    recon.integrate(**{**good, "depth": depth, "features": features})
    recon.integrate(**{**good, "depth": np.full((SIZE, SIZE), np.nan, np.float32)})
    assert recon.num_feature_voxels > 0
    stored = recon._grid._feats[:recon.num_feature_voxels].astype(np.float32)
    assert np.isfinite(stored).all()
    verts, feats = recon.featurized_vertices()
    assert len(verts) > 100 and np.isfinite(verts).all() and np.isfinite(feats).all()


# ---------------------------------------------------------------- sampling

def test_sample_vertices_is_seeded_without_replacement_and_pads_with_a_mask():
    rng = np.random.default_rng(3)
    verts = rng.standard_normal((100, 3)).astype(np.float32)
    feats = np.concatenate([verts, np.arange(100, dtype=np.float32)[:, None]], axis=1)
    xyz, feat, mask = sample_vertices(verts, feats, 40, 7)
    assert xyz.shape == (40, 3) and feat.shape == (40, 4) and mask.shape == (40,) and mask.all()
    assert len(np.unique(feat[:, 3])) == 40                       # without replacement
    np.testing.assert_array_equal(feat[:, :3], xyz)               # rows stay paired
    again = sample_vertices(verts, feats, 40, np.random.default_rng(7))
    np.testing.assert_array_equal(again[0], xyz)                  # seed == generator with that seed
    assert not np.array_equal(sample_vertices(verts, feats, 40, 8)[0], xyz)

    xyz, feat, mask = sample_vertices(verts[:10], feats[:10], 16, 0)
    assert mask[:10].all() and not mask[10:].any()
    assert (xyz[10:] == 0).all() and (feat[10:] == 0).all()
    assert sorted(feat[:10, 3]) == list(range(10))
    empty = sample_vertices(np.zeros((0, 3)), np.zeros((0, 4)), 5, 0)
    assert not empty[2].any() and empty[1].shape == (5, 4)

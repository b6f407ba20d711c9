"""Benchmark: plain open3d ScalableTSDFVolume vs FeatureTSDF on the same recorded frames.

The frames are a table-top scene (a 1.0 x 0.8 m table with three boxes over a floor) ray-cast
from a camera moving on an arc around it (fovy 45 deg, ~1.1 m away), so no simulator is needed.
Both reconstructions integrate the same frames in the same run, interleaved frame by frame so
that load from other processes hits both alike. Reported per (image size, F):
- per-frame integrate time (median over frames) of (a) plain TSDF and (b) FeatureTSDF, and b/a;
- vertex extraction (open3d marching cubes on the plain volume) and featurized_vertices()
  (extraction + featurization) on the FeatureTSDF;
- bytes per feature voxel = memory_bytes() / feature voxels.
Each configuration runs --passes times; every pass is printed and the pass with the lowest
FeatureTSDF median is the summary row (the least disturbed by other load).

    python tools/bench_reconstruction.py [--sizes 128 256] [--dims 64 384] [--frames 30]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

if "--omp-threads" in sys.argv:  # OpenMP reads this once, at open3d's import: set it before
    os.environ["OMP_NUM_THREADS"] = sys.argv[sys.argv.index("--omp-threads") + 1]

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import torch  # noqa: E402

from mindmap.config import ReconstructionConfig
from mindmap.reconstruction import FeatureTSDF

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' synthetic fixtures
from fixtures.synthetic_scene import intrinsics_matrix, orbit_poses, render, tabletop_scene

_TSDF = o3d.pipelines.integration


def record(size: int, frames: int):
    """Depth, rgb and poses of the moving camera: the 'recorded' frames both methods integrate."""
    scene, k = tabletop_scene(), intrinsics_matrix(size, size, fovy_deg=45.0)
    poses = orbit_poses(frames, radius=0.9, height=0.7, sweep_deg=120.0, start_deg=-60.0)
    out = []
    for pose in poses:
        depth, ids, _ = render(scene, k, pose, size, size)
        rgb = np.stack([(ids * 50 + 80) % 256] * 3, axis=-1).astype(np.uint8)
        out.append((depth, rgb, pose))
    return k, out


def plain_integrate(volume, intrinsic, depth, rgb, pose, depth_max: float) -> None:
    """What a geometry-only pipeline does per frame: wrap the images, integrate."""
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.geometry.Image(rgb), o3d.geometry.Image(depth), depth_scale=1.0,
        depth_trunc=depth_max, convert_rgb_to_intensity=False)
    volume.integrate(rgbd, intrinsic, np.linalg.inv(pose))


def run_pass(cfg, k, frames, features):
    size = frames[0][0].shape[0]
    volume = _TSDF.ScalableTSDFVolume(voxel_length=cfg.voxel_size,
                                      sdf_trunc=cfg.truncation_voxels * cfg.voxel_size,
                                      color_type=_TSDF.TSDFVolumeColorType.RGB8)
    intrinsic = o3d.camera.PinholeCameraIntrinsic(size, size, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    recon = FeatureTSDF(cfg, feature_dim=features.shape[-1])
    plain, feat = [], []
    for depth, rgb, pose in frames:
        t0 = time.perf_counter()
        plain_integrate(volume, intrinsic, depth, rgb, pose, cfg.depth_max)
        t1 = time.perf_counter()
        recon.integrate(depth, rgb, features, k, pose)
        t2 = time.perf_counter()
        plain.append(t1 - t0)
        feat.append(t2 - t1)
    t0 = time.perf_counter()
    mesh = volume.extract_triangle_mesh()
    t1 = time.perf_counter()
    verts, _ = recon.featurized_vertices()
    t2 = time.perf_counter()
    return dict(plain=np.median(plain) * 1e3, feat=np.median(feat) * 1e3,
                extract=(t1 - t0) * 1e3, featurized=(t2 - t1) * 1e3,
                verts=len(verts), mesh_verts=len(mesh.vertices), voxels=recon.num_feature_voxels,
                bytes_per_voxel=recon.memory_bytes() / max(recon.num_feature_voxels, 1),
                memory_mb=recon.memory_bytes() / 2 ** 20)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--dims", type=int, nargs="+", default=[64, 384])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--feature-size", type=int, default=0,
                        help="feature image H = W (0: the image size, i.e. features upsampled to it)")
    parser.add_argument("--dtype", default="float16", choices=["float16", "float32"])
    parser.add_argument("--alpha", type=float, default=1.0, help="blend_alpha (1.0 = overwrite)")
    parser.add_argument("--torch-threads", type=int, default=0, help="0: leave torch's default")
    parser.add_argument("--omp-threads", type=int, default=0,
                        help="OMP_NUM_THREADS for open3d (0: its default); 1 is steadier on a busy machine")
    args = parser.parse_args()
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    cfg = ReconstructionConfig(feature_dtype=args.dtype, blend_alpha=args.alpha)
    rng = np.random.default_rng(0)
    print(f"open3d {o3d.__version__}, OMP_NUM_THREADS {os.environ.get('OMP_NUM_THREADS', 'unset')}, "
          f"torch threads {torch.get_num_threads()}, {args.frames} frames, "
          f"dtype {args.dtype}, alpha {args.alpha}")
    header = ("size", "F", "pass", "plain ms", "feat ms", "ratio", "extract ms", "featurized ms",
              "vertices", "feat voxels", "B/voxel", "MiB")
    print(" | ".join(header))
    summary = []
    for size in args.sizes:
        k, frames = record(size, args.frames)
        fsize = args.feature_size or size
        for dim in args.dims:
            features = rng.standard_normal((fsize, fsize, dim)).astype(np.float32)
            runs = [run_pass(cfg, k, frames, features) for _ in range(args.passes)]
            for i, r in enumerate(runs):
                print(f"{size} | {dim} | {i} | {r['plain']:.2f} | {r['feat']:.2f} | {r['feat'] / r['plain']:.2f} | "
                      f"{r['extract']:.0f} | {r['featurized']:.0f} | {r['verts']} | {r['voxels']} | "
                      f"{r['bytes_per_voxel']:.0f} | {r['memory_mb']:.1f}", flush=True)
            summary.append((size, dim, min(runs, key=lambda r: r["feat"])))
    print("\nsummary (least disturbed pass)\n| size | F | plain ms | FeatureTSDF ms | ratio | extract ms "
          "| featurized_vertices ms | B/feature voxel |\n|---|---|---|---|---|---|---|---|")
    for size, dim, r in summary:
        print(f"| {size}x{size} | {dim} | {r['plain']:.1f} | {r['feat']:.1f} | {r['feat'] / r['plain']:.2f} | "
              f"{r['extract']:.0f} | {r['featurized']:.0f} | {r['bytes_per_voxel']:.0f} |")


if __name__ == "__main__":
    main()

"""Which voxels a depth frame observes, and which pixel's feature each of them gets.

Camera frame: OpenCV axes (x right, y down, z forward); depth is z-depth in metres; pixel (u, v)
has its centre at integer coordinates. Signed distances are measured along the ray, like open3d's
TSDF (positive in front of the surface).

Two vectorised steps per frame:
1. `band_samples`: every (strided) valid pixel's ray is marched over [-trunc, +trunc] around its
   measured surface point at one-voxel steps; the voxels hit are the candidates (duplicates
   included, removed later without sorting).
2. `band_test`: each distinct candidate voxel CENTRE is projected back into the image; it is kept
   when that pixel has a valid depth and the centre lies within the truncation band of it. A voxel
   behind a nearer (occluding) surface by more than the band fails the test, so it is untouched.
"""
from __future__ import annotations

import numpy as np

_STRIDE_PERCENTILE = 90  # pixel stride chosen so 90 % of rays are <= 1 voxel apart


def pixel_stride(depth: np.ndarray, valid: np.ndarray, focal: float, voxel_size: float) -> int:
    """Largest pixel stride keeping neighbouring rays at most one voxel apart at the 90th
    percentile of valid depth (high-resolution images need not march every pixel)."""
    coarse = depth[::8, ::8][valid[::8, ::8]]
    if coarse.size == 0:
        return 1
    far = float(np.percentile(coarse, _STRIDE_PERCENTILE))
    return max(1, int(voxel_size * focal / far))


def band_samples(depth, valid, intrinsics, cam_to_world, voxel_size, trunc_voxels, stride=1):
    """Voxel keys (3, n) int32 hit by marching every stride-th valid pixel's ray over the band."""
    d = depth[::stride, ::stride]
    ok = valid[::stride, ::stride]
    v, u = np.nonzero(ok)
    z = d[v, u]
    xn = (u * stride - intrinsics[0, 2]) / intrinsics[0, 0]
    yn = (v * stride - intrinsics[1, 2]) / intrinsics[1, 1]
    ray_len = z * np.sqrt(1.0 + xn * xn + yn * yn)                       # metres to the surface
    steps = np.arange(-trunc_voxels, trunc_voxels + 1, dtype=np.float32) * voxel_size
    scale = 1.0 + steps[None, :] / ray_len[:, None].astype(np.float32)   # (n, steps) along the ray
    rot = cam_to_world[:3, :3] / voxel_size
    origin = cam_to_world[:3, 3] / voxel_size
    keys = np.empty((3, scale.size), dtype=np.int32)
    for axis in range(3):
        # Surface point in voxel units along this world axis, then moved along the ray.
        surf = (z * (rot[axis, 0] * xn + rot[axis, 1] * yn + rot[axis, 2])).astype(np.float32)
        keys[axis] = np.floor(origin[axis] + surf[:, None] * scale).ravel()
    return keys


def band_test(keys, depth, valid, intrinsics, cam_to_world, voxel_size, trunc):
    """For voxel keys (3, n): keep mask (n,) and the pixel coordinates (u, v) (float, continuous)
    where each kept voxel centre projects. `depth` must be 0 wherever `valid` is False."""
    h, w = depth.shape
    centre = (keys.astype(np.float32) + 0.5) * voxel_size
    world_to_cam = cam_to_world[:3, :3].T
    rel = centre - cam_to_world[:3, 3, None].astype(np.float32)
    x, y, z = (world_to_cam.astype(np.float32) @ rel)
    with np.errstate(divide="ignore", invalid="ignore"):
        xn, yn = x / z, y / z
    u = intrinsics[0, 0] * xn + intrinsics[0, 2]
    v = intrinsics[1, 1] * yn + intrinsics[1, 2]
    ui, vi = np.rint(u), np.rint(v)
    inside = (z > 0) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    pix = np.where(inside, vi * w + ui, 0).astype(np.int64)
    d = depth.ravel()[pix]
    sdf = (d - z) * np.sqrt(1.0 + xn * xn + yn * yn)                       # along the ray, metres
    keep = inside & (d > 0) & (np.abs(sdf) <= trunc)
    return keep, u[keep], v[keep]


def feature_index(u, v, image_shape, feature_shape) -> np.ndarray:
    """Row of the (h*w, F) feature image nearest to continuous pixel (u, v) of an (H, W) image."""
    (big_h, big_w), (h, w) = image_shape, feature_shape
    fu = np.clip(np.floor((u + 0.5) * (w / big_w)), 0, w - 1).astype(np.int64)
    fv = np.clip(np.floor((v + 0.5) * (h / big_h)), 0, h - 1).astype(np.int64)
    return fv * w + fu

"""Which voxels a depth frame observes, and which pixel's feature each of them gets.

Camera frame: OpenCV axes (x right, y down, z forward); depth is z-depth in metres; pixel (u, v)
has its centre at integer coordinates. Signed distances are measured along the ray, like open3d's
TSDF (positive in front of the surface).

Voxel-centric and vectorised, in two steps per frame:
1. `band_cells`: every (strided) valid pixel's ray is marched over [-trunc, +trunc] around its
   measured surface point at <= 2-voxel steps; the 4x4x4-voxel cells hit are the candidates
   (deduplicated on a dense scratch grid, no sort). Marching single voxels instead misses ~25 %
   of band voxels (rays pass between voxel centres); whole cells miss < 0.5 %.
2. `band_voxels`: every voxel CENTRE of those cells is projected into the image; it is kept when
   that pixel has a valid depth and the centre lies within the truncation band of it, exactly the
   test the TSDF applies. A voxel behind a nearer (occluding) surface by more than the band fails
   it, so it is untouched.
"""
from __future__ import annotations

import numpy as np

_STRIDE_PERCENTILE = 75  # pixel stride chosen so 75 % of rays are <= 1 voxel apart


def pixel_stride(depth: np.ndarray, valid: np.ndarray, focal: float, voxel_size: float) -> int:
    """Largest pixel stride keeping neighbouring rays at most one voxel apart at the 75th
    percentile of valid depth: high-resolution images need not march every pixel (checked
    against brute force on the benchmark frames: < 0.5 % of band voxels missed)."""
    coarse = depth[::8, ::8][valid[::8, ::8]]
    if coarse.size == 0:
        return 1
    far = float(np.percentile(coarse, _STRIDE_PERCENTILE))
    return max(1, int(voxel_size * focal / far))


CELL = 4                   # candidate cell edge in voxels (a power of two)
_CELL_SHIFT = 2
CELL_OFFSETS = np.stack(np.meshgrid(*[np.arange(CELL)] * 3, indexing="ij")).reshape(3, -1).astype(np.int32)
_DENSE_LIMIT = 1 << 24     # cells in a frame's bounding box deduplicated on a dense grid


def band_cells(depth, valid, intrinsics, cam_to_world, voxel_size, trunc_voxels, stride=1):
    """Distinct cell keys (3, m) int32 (cell = voxel key // CELL) met by marching every
    stride-th valid pixel's ray over the truncation band."""
    d = depth[::stride, ::stride]
    v, u = np.nonzero(valid[::stride, ::stride])
    z = d[v, u]
    xn = (u * stride - intrinsics[0, 2]) / intrinsics[0, 0]
    yn = (v * stride - intrinsics[1, 2]) / intrinsics[1, 1]
    ray_len = z * np.sqrt(1.0 + xn * xn + yn * yn)                       # metres to the surface
    count = 2 * int(np.ceil(trunc_voxels / (CELL / 2))) + 1             # steps <= CELL/2 voxels
    steps = np.linspace(-trunc_voxels, trunc_voxels, count, dtype=np.float32) * voxel_size
    scale = 1.0 + steps[None, :] / ray_len[:, None].astype(np.float32)   # (n, steps) along the ray
    rot = cam_to_world[:3, :3] / (voxel_size * CELL)
    origin = cam_to_world[:3, 3] / (voxel_size * CELL)
    cells = np.empty((3, scale.size), dtype=np.int32)
    for axis in range(3):
        # Surface point in cell units along this world axis, then moved along the ray.
        surf = (z * (rot[axis, 0] * xn + rot[axis, 1] * yn + rot[axis, 2])).astype(np.float32)
        cells[axis] = np.floor(origin[axis] + surf[:, None] * scale).ravel()
    return _distinct(cells)


def _distinct(cells: np.ndarray) -> np.ndarray:
    """Distinct columns of cells (3, n) int32: marks on a dense grid over their bounding box."""
    if cells.shape[1] == 0:
        return cells
    lo = cells.min(axis=1).astype(np.int64)
    shape = cells.max(axis=1).astype(np.int64) - lo + 1
    if shape.prod() > _DENSE_LIMIT:                       # huge box: fall back to a sort
        return np.unique(cells, axis=1)
    flat = ((cells[0] - lo[0]) * shape[1] + (cells[1] - lo[1])) * shape[2] + (cells[2] - lo[2])
    marks = np.zeros(int(shape.prod()), dtype=bool)
    marks[flat] = True
    return (np.array(np.unravel_index(np.flatnonzero(marks), tuple(shape))) + lo[:, None]).astype(np.int32)


def band_voxels(cells, depth, intrinsics, cam_to_world, voxel_size, trunc):
    """Voxels of `cells` (3, m) whose centre lies within `trunc` metres (along the ray) of the
    depth at the pixel it projects to. Returns, per kept voxel, its cell's index into `cells`,
    its offset 0..63 inside the cell (see `voxel_keys`) and the continuous pixel coordinates u, v
    of its centre. `depth` must be 0 wherever it is not a valid measurement."""
    h, w = depth.shape
    world_to_cam = cam_to_world[:3, :3].T
    # Camera coordinates = per-cell corner term + per-offset term: (m, 1) + (1, 64) broadcasts.
    corner = world_to_cam @ (cells * (voxel_size * CELL) - cam_to_world[:3, 3, None])
    within = world_to_cam @ ((CELL_OFFSETS + 0.5) * voxel_size)
    x, y, z = (corner.astype(np.float32)[:, :, None] + within.astype(np.float32)[:, None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.float32(1.0) / z
        u = x * (np.float32(intrinsics[0, 0]) * inv_z) + np.float32(intrinsics[0, 2] + 0.5)
        v = y * (np.float32(intrinsics[1, 1]) * inv_z) + np.float32(intrinsics[1, 2] + 0.5)
        # u, v are shifted by half a pixel: truncation to int is then rounding to the nearest pixel.
        inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        pix = v.astype(np.int32) * w + u.astype(np.int32)
    pix[~inside] = 0
    gap = depth.ravel()[pix] - z                     # z-distance to the surface; pixel depth 0 = none
    # Along-ray distance^2 = gap^2 * |p|^2 / z^2 (no sqrt); depth 0 (gap = -z) fails via z > 0.
    ray = gap * gap * (x * x + y * y + z * z)
    keep = inside & (ray <= np.float32(trunc * trunc) * (z * z)) & (gap > -z)
    keep = np.flatnonzero(keep)
    u, v = u.ravel()[keep] - np.float32(0.5), v.ravel()[keep] - np.float32(0.5)
    return keep >> 6, keep & 63, u, v                    # 64 = CELL ** 3


def voxel_keys(cells, cell_index, offset) -> np.ndarray:
    """Voxel keys (3, k) int32 of (cell, offset) pairs from `band_voxels`."""
    return (cells[:, cell_index] << _CELL_SHIFT) + CELL_OFFSETS[:, offset]


def feature_index(u, v, image_shape, feature_shape) -> np.ndarray:
    """Row of the (h*w, F) feature image nearest to continuous pixel (u, v) of an (H, W) image."""
    (big_h, big_w), (h, w) = image_shape, feature_shape
    fu = np.clip(np.floor((u + 0.5) * (w / big_w)), 0, w - 1).astype(np.int64)
    fv = np.clip(np.floor((v + 0.5) * (h / big_h)), 0, h - 1).astype(np.int64)
    return fv * w + fu

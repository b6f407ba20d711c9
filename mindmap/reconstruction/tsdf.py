"""FeatureTSDF: open3d's ScalableTSDFVolume for geometry plus a parallel sparse feature grid.

Frames and units: world metres; `cam_to_world` is a 4x4 camera-to-world transform with OpenCV
camera axes (x right, y down, z forward); `depth` is metric z-depth (distance along the optical
axis), `intrinsics` the 3x3 pinhole matrix of the depth image in pixels.
"""
from __future__ import annotations

import numpy as np
import open3d as o3d

from mindmap.config import ReconstructionConfig

from . import fusion, validation
from .feature_grid import FeatureGrid

_TSDF = o3d.pipelines.integration
# pixels farther than this many truncation bands outside the workspace are not integrated: a voxel is
# updated only within one band of its pixel's depth, which is at most ~1.5 bands along a ray at the
# image corners (75 deg fov); the rest covers the marching-cubes neighbour of the crop boundary
WORKSPACE_MARGIN = 2.5


def _rigid_inverse(pose: np.ndarray) -> np.ndarray:
    """World-to-camera from camera-to-world (open3d's extrinsic); exact for rigid transforms."""
    inv = np.eye(4)
    inv[:3, :3] = pose[:3, :3].T
    inv[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inv


class FeatureTSDF:
    """Per-episode spatial memory: TSDF geometry whose mesh vertices carry fused features.

    Geometry is open3d's legacy ScalableTSDFVolume (voxel_size, truncation = truncation_voxels *
    voxel_size). Features live in a sparse grid on the same voxel lattice; each frame updates only
    voxels whose centre lies within the truncation band of the observed, non-occluded surface:
    f <- alpha * measured + (1 - alpha) * f, the first observation copies.

    workspace: optional (xmin, ymin, zmin, xmax, ymax, zmax) world box; with
    cfg.crop_to_workspace, vertices outside it are dropped, no features are stored outside it, and
    depth pixels whose surface lies far outside it are not integrated (see WORKSPACE_MARGIN).
    """

    def __init__(self, cfg: ReconstructionConfig, feature_dim: int, workspace=None):
        if int(feature_dim) != feature_dim or feature_dim < 1:
            raise ValueError(f"feature_dim: expected a positive int, got {feature_dim!r}")
        if not cfg.voxel_size > 0 or cfg.truncation_voxels < 1:
            raise ValueError("cfg: expected voxel_size > 0 and truncation_voxels >= 1")
        if not 0.0 < cfg.blend_alpha <= 1.0:
            raise ValueError(f"cfg.blend_alpha: expected a value in (0, 1], got {cfg.blend_alpha}")
        if not 0.0 <= cfg.depth_min < cfg.depth_max:
            raise ValueError(f"cfg: expected 0 <= depth_min < depth_max, got {cfg.depth_min}, {cfg.depth_max}")
        self.cfg = cfg
        self.feature_dim = int(feature_dim)
        self.trunc = cfg.truncation_voxels * cfg.voxel_size   # metres
        self.workspace = self._check_workspace(workspace)
        self._grid = FeatureGrid(cfg.voxel_size, self.feature_dim, np.dtype(cfg.feature_dtype))
        self._intrinsics_cache: dict = {}
        self._rays: dict = {}
        self.reset()

    @staticmethod
    def _check_workspace(workspace):
        if workspace is None:
            return None
        box = np.asarray(workspace, dtype=np.float64)
        if box.shape != (6,) or not np.isfinite(box).all() or (box[:3] >= box[3:]).any():
            raise ValueError("workspace: expected (xmin, ymin, zmin, xmax, ymax, zmax) with min < max")
        return box

    def reset(self) -> None:
        """Forget everything (call at the start of each episode)."""
        self._volume = _TSDF.ScalableTSDFVolume(
            voxel_length=self.cfg.voxel_size, sdf_trunc=self.trunc,
            color_type=_TSDF.TSDFVolumeColorType.RGB8)
        self._grid.reset()
        self._mesh = None          # cached marching-cubes mesh, invalidated by integrate
        self.frames = 0

    def memory_bytes(self) -> int:
        """Bytes held by the feature grid (arrays' allocated capacity). The open3d TSDF's own
        memory is not exposed by open3d and is not included."""
        return self._grid.nbytes()

    @property
    def num_feature_voxels(self) -> int:
        return self._grid.num_voxels

    # ------------------------------------------------------------------ integration

    def _o3d_intrinsics(self, k: np.ndarray, width: int, height: int):
        key = (width, height, *k[:2].ravel())
        if key not in self._intrinsics_cache:
            self._intrinsics_cache[key] = o3d.camera.PinholeCameraIntrinsic(
                width, height, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        return self._intrinsics_cache[key]

    def integrate(self, depth, rgb, features, intrinsics, cam_to_world, mask=None) -> None:
        """Fuse one RGB-D + feature frame.

        depth (H,W) float32 metric z-depth; 0, NaN, inf or outside [depth_min, depth_max] means no
        measurement. rgb (H,W,3) uint8. features (h,w,F) float32 with h <= H, w <= W: a voxel centre
        projected to pixel (u, v) reads the nearest feature pixel after scaling to (h, w); pixels
        with non-finite features are skipped. intrinsics 3x3 of the depth image; cam_to_world 4x4
        (OpenCV axes); mask (H,W) bool, True where integration is allowed (robot masked out).
        """
        depth = validation.check_depth(depth)
        shape = depth.shape
        rgb = validation.check_rgb_like_depth(rgb, shape)
        features = validation.check_features(features, shape, self.feature_dim)
        k = validation.check_intrinsics(intrinsics)
        pose = validation.check_pose(cam_to_world)
        mask = validation.check_mask(mask, shape)

        with np.errstate(invalid="ignore"):   # NaN compares False: it is simply invalid
            valid = (depth >= self.cfg.depth_min) & (depth <= self.cfg.depth_max)
        if mask is not None:
            valid &= mask
        if self.workspace is not None and self.cfg.crop_to_workspace:
            valid &= self._sees_workspace(depth, k, pose)
        clean = np.where(valid, depth, np.float32(0.0))   # open3d skips depth 0

        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(rgb), o3d.geometry.Image(clean), depth_scale=1.0,
            depth_trunc=self.cfg.depth_max, convert_rgb_to_intensity=False)
        self._volume.integrate(rgbd, self._o3d_intrinsics(k, shape[1], shape[0]), _rigid_inverse(pose))
        self._fuse_features(clean, valid, features, k, pose)
        self._mesh = None
        self.frames += 1

    def _fuse_features(self, clean, valid, features, k, pose) -> None:
        cfg = self.cfg
        stride = fusion.pixel_stride(clean, valid, min(k[0, 0], k[1, 1]), cfg.voxel_size)
        cells = fusion.band_cells(clean, valid, k, pose, cfg.voxel_size, cfg.truncation_voxels, stride)
        crop = self.workspace is not None and cfg.crop_to_workspace
        if crop:   # cull whole cells first: their voxels need not be tested
            cells = cells[:, self._in_workspace(cells, fusion.CELL)]
        cell, offset, u, v = fusion.band_voxels(cells, clean, k, pose, cfg.voxel_size, self.trunc)
        if crop:
            inside = self._in_workspace(fusion.voxel_keys(cells, cell, offset))
            cell, offset, u, v = cell[inside], offset[inside], u[inside], v[inside]
        if len(cell) == 0:
            return
        address = self._grid.locate_cells(cells, fusion.CELL, cell, offset)
        rows = fusion.feature_index(u, v, clean.shape, features.shape[:2])
        self._grid.fuse(address, features.reshape(-1, self.feature_dim), rows, cfg.blend_alpha)

    def _sees_workspace(self, depth, k, pose) -> np.ndarray:
        """(H,W) bool: pixels whose surface point lies within the workspace box dilated by
        WORKSPACE_MARGIN truncation bands. Farther pixels (floor, walls, metres away) could only
        touch voxels outside the crop, yet made up ~97 % of the mesh that marching cubes walked."""
        height, width = depth.shape
        key = (height, width, *k[:2].ravel())
        if key not in self._rays:   # camera-frame ray directions with z = 1, per intrinsics
            u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
            self._rays[key] = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]], axis=-1)
        rays = self._rays[key]
        with np.errstate(invalid="ignore"):
            z = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        margin = WORKSPACE_MARGIN * self.trunc
        lo, hi = self.workspace[:3] - margin, self.workspace[3:] + margin
        inside = np.ones(depth.shape, dtype=bool)
        for axis in range(3):  # world coordinate = R[axis] . (x z, y z, z) + t[axis], one axis at a time
            r = pose[axis, :3].astype(np.float32)
            world = (r[0] * rays[..., 0] + r[1] * rays[..., 1] + r[2]) * z + np.float32(pose[axis, 3])
            inside &= (world >= lo[axis]) & (world <= hi[axis])
        return inside

    def _in_workspace(self, keys: np.ndarray, cell: int = 1) -> np.ndarray:
        """Which keys (3, n) of `cell`-voxel cubes touch the workspace box dilated by one voxel
        (so that vertices on the box boundary still find a feature voxel)."""
        vs = self.cfg.voxel_size
        lo = (np.floor(self.workspace[:3] / vs).astype(np.int64) - 1) // cell
        hi = (np.floor(self.workspace[3:] / vs).astype(np.int64) + 1) // cell
        return ((keys >= lo[:, None]) & (keys <= hi[:, None])).all(axis=0)

    # ------------------------------------------------------------------ queries

    def _mesh_vertices(self):
        if self._mesh is None:
            mesh = self._volume.extract_triangle_mesh()
            self._mesh = (np.asarray(mesh.vertices, dtype=np.float32),
                          np.asarray(mesh.vertex_colors, dtype=np.float32))
        return self._mesh

    def _featurized(self):
        verts, colors = self._mesh_vertices()
        if len(verts) and self.workspace is not None and self.cfg.crop_to_workspace:
            box = self.workspace
            inside = ((verts >= box[:3]) & (verts <= box[3:])).all(axis=1)
            verts, colors = verts[inside], colors[inside]
        rows = self._grid.nearest(verts) if len(verts) else np.zeros(0, np.int32)
        seen = rows >= 0        # drop vertices with no observed feature within one voxel
        return verts[seen], self._grid.features(rows[seen]), colors[seen]

    def featurized_vertices(self, with_rgb: bool = False):
        """Marching-cubes mesh vertices (N,3) float32 world metres and their features (N,F)
        float32: each vertex takes its nearest observed feature voxel's feature (own voxel, else
        the 26 neighbours); vertices without one, or outside the workspace when cropping, are
        dropped. with_rgb=True also returns the fused colours (N,3) in [0,1] (for pictures)."""
        verts, feats, colors = self._featurized()
        return (verts, feats, colors) if with_rgb else (verts, feats)

    def save_ply(self, path, color: str = "pca") -> None:
        """Write the featurized vertices as a PLY point cloud coloured by `color`: "rgb" (fused
        image colour) or "pca" (first three principal components of the features)."""
        from .export import write_point_cloud
        if color not in ("pca", "rgb"):
            raise ValueError(f"color: expected 'pca' or 'rgb', got {color!r}")
        verts, feats, colors = self._featurized()
        write_point_cloud(path, verts, feats, colors, color)

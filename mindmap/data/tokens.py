"""Turning observations into policy tokens: the ONE code path shared by the dataset builder and the
closed-loop evaluation, so training and deployment see identical inputs.

Frames: world metres; cam_to_world 4x4 with OpenCV axes; quaternions w-x-y-z.
"""
from __future__ import annotations

import numpy as np
import torch

from mindmap.config import ConfigError, ExperimentConfig, FeaturesConfig
from mindmap.device import prepare
from mindmap.features import FeatureExtractor, feature_pixel_centres, make_extractor
from mindmap.features.pca import PCA
from mindmap.geometry import pixels_to_world
from mindmap.policy.geometry import quat_to_rot6d
from mindmap.reconstruction import FeatureTSDF, sample_vertices
from mindmap.tasks.api import TaskSpec


def backproject_feature_pixels(depth: np.ndarray, features: np.ndarray, intrinsics: np.ndarray,
                               cam_to_world: np.ndarray, depth_min: float, depth_max: float):
    """RGB-D tokens: each feature pixel's centre lifted to a world point with the depth under it.

    depth (H,W) metres z-depth; features (h,w,C). Returns xyz (h*w,3) float32 world metres,
    feat (h*w,C) float32, mask (h*w,) bool (False where the depth is missing or out of range).
    """
    height, width = depth.shape
    h, w = features.shape[:2]
    centres = feature_pixel_centres(h, w, height, width).reshape(-1, 2)   # (x, y) image pixels
    u, v = centres[:, 0] - 0.5, centres[:, 1] - 0.5                       # OpenCV: integer = pixel centre
    cols = np.clip(np.round(u).astype(int), 0, width - 1)
    rows = np.clip(np.round(v).astype(int), 0, height - 1)
    z = depth[rows, cols].astype(np.float64)
    valid = np.isfinite(z) & (z >= depth_min) & (z <= depth_max)
    z = np.where(valid, z, 0.0)
    xyz = pixels_to_world(u, v, z, intrinsics, cam_to_world).astype(np.float32)
    feat = features.reshape(h * w, -1).astype(np.float32)
    xyz[~valid] = 0.0
    feat = np.where(valid[:, None], feat, 0.0).astype(np.float32)
    return xyz, feat, valid


COLOUR_SCALE = 4.0  # centred mean RGB x 4: a patch's colour spread (~0.2) near the median PCA channel's (~1)


def token_feature_dim(features: FeaturesConfig, reduced_dim: int) -> int:
    """Channels of a token's feature: the PCA's or, without one, the extractor's (reduced_dim), plus the appended
    colour's three."""
    return reduced_dim + 3 * features.append_colour


def cell_colours(rgb: np.ndarray, h: int, w: int) -> np.ndarray:
    """uint8 (B,H,W,3) -> float32 (B,h,w,3): each feature cell's mean colour in [0, 1], centred and scaled by
    COLOUR_SCALE (adaptive average pooling over the cell's pixels)."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float().div_(255.0)
    pooled = torch.nn.functional.adaptive_avg_pool2d(x, (h, w)).permute(0, 2, 3, 1).numpy()
    return (COLOUR_SCALE * (pooled - 0.5)).astype(np.float32)


def cell_share(mask: np.ndarray, h: int, w: int) -> np.ndarray:
    """(h, w) share of the True pixels of an (H, W) mask in each feature cell; cell edges at floor(k * H / h)."""
    height, width = mask.shape
    rows, cols = np.linspace(0, height, h + 1).astype(int), np.linspace(0, width, w + 1).astype(int)
    hits = np.add.reduceat(np.add.reduceat(np.asarray(mask, np.int64), rows[:-1], axis=0), cols[:-1], axis=1)
    return hits / np.outer(np.diff(rows), np.diff(cols))


def robot_cells(robot_mask: np.ndarray, h: int, w: int) -> np.ndarray:
    """(h*w,) bool, row-major like the tokens: feature cell (i, j) of an (H, W) image shows any robot pixel."""
    return (cell_share(robot_mask, h, w) > 0).reshape(-1)


def keypose_arrays(pos, quat, closedness, head_yaw) -> dict:
    """Keypose arrays (..., E, 3/4), (..., E), (...) -> dict with pos, rot6d, closedness, head_yaw float32."""
    rot6d = quat_to_rot6d(torch.as_tensor(np.asarray(quat), dtype=torch.float64)).numpy()
    return {"pos": np.asarray(pos, np.float32), "rot6d": rot6d.astype(np.float32),
            "closedness": np.asarray(closedness, np.float32), "head_yaw": np.asarray(head_yaw, np.float32)}


def history_indices(reached_frame: np.ndarray, t: int, k: int) -> tuple[np.ndarray, int] | None:
    """Indices of the last k keyposes reached at or before frame t (oldest repeated as padding),
    and the index of the target keypose (the first not yet reached). None after the last keypose."""
    reached = np.flatnonzero(reached_frame <= t)
    later = np.flatnonzero(reached_frame > t)
    if len(reached) == 0 or len(later) == 0:
        return None
    last = reached[-k:]
    padded = np.concatenate([np.full(k - len(last), last[0]), last])
    return padded, int(later[0])


class TokenBuilder:
    """Feature extraction, the per-episode FeatureTSDF and token assembly for one run config."""

    def __init__(self, cfg: ExperimentConfig, spec: TaskSpec, pca: PCA | None = None,
                 extractor: FeatureExtractor | None = None):
        self.cfg, self.spec, self.pca = cfg, spec, pca
        # pass one to share a loaded model; else it runs on runtime.device (the PCA and the map stay on the host)
        self.extractor = extractor or make_extractor(cfg.features, prepare(cfg.runtime), cfg.runtime.precision)
        scale = cfg.model.external_grid_scale
        if scale < 1:
            raise ConfigError(f"model.external_grid_scale={scale}: must be an integer >= 1")
        # a finer external grid: the same image fed to the same model at scale x input_size
        self.external_extractor = (self.extractor.resized(cfg.features.input_size * scale) if scale > 1
                                   else self.extractor)
        self.feature_dim = token_feature_dim(cfg.features, pca.dim if pca is not None else self.extractor.dim)
        self.recon = FeatureTSDF(cfg.reconstruction, feature_dim=self.feature_dim, workspace=spec.workspace)

    def features(self, rgb: np.ndarray, extractor: FeatureExtractor | None = None) -> np.ndarray:
        """uint8 (B,H,W,3) -> float32 (B,h,w,C) after the optional PCA (the ego extractor unless given), with
        features.append_colour the cells' colours (cell_colours) as the last three channels."""
        feats = (extractor or self.extractor).extract(rgb)
        b, h, w, c = feats.shape
        if self.pca is not None:
            feats = self.pca.transform(feats.reshape(-1, c)).reshape(b, h, w, -1)
        if self.cfg.features.append_colour:
            feats = np.concatenate([feats, cell_colours(rgb, h, w)], axis=-1)
        return feats.astype(np.float32)

    def reset(self) -> None:
        self.recon.reset()

    def integrate(self, rgb, depth, intrinsics, cam_to_world, robot_mask, features) -> None:
        """Fuse one ego frame into the map; the robot's own pixels are excluded."""
        self.recon.integrate(depth, rgb, features, intrinsics, cam_to_world, mask=~np.asarray(robot_mask, bool))

    def camera_tokens(self, depth, intrinsics, cam_to_world, features) -> tuple:
        rc = self.cfg.reconstruction
        return backproject_feature_pixels(depth, features, intrinsics, cam_to_world, rc.depth_min, rc.depth_max)

    def external_tokens(self, rgb, depth, intrinsics, cam_to_world, robot_mask) -> tuple:
        """The external camera's tokens of one (H,W,3) uint8 frame, on a grid model.external_grid_scale times the
        ego's; with model.external_without_robot those on the robot are masked out."""
        features = self.features(rgb[None], self.external_extractor)[0]
        xyz, feat, mask = self.camera_tokens(depth, intrinsics, cam_to_world, features)
        if self.cfg.model.external_without_robot:
            mask = mask & ~robot_cells(robot_mask, *features.shape[:2])
        return xyz, feat, mask

    def mesh_tokens(self, rng: np.random.Generator) -> tuple:
        # the map's vertices, features and fused colours, kept: a recorder shows them without a second extraction
        self.last_vertices = self.recon.featurized_vertices(with_rgb=True)
        verts, feats, _ = self.last_vertices
        return sample_vertices(verts, feats, self.cfg.reconstruction.num_vertices, rng)

"""Input checks for FeatureTSDF.integrate: every failure is a ValueError naming the argument.

Invalid depth VALUES are not errors (they mean "no measurement"); wrong shapes, dtypes, poses
and intrinsics are.
"""
from __future__ import annotations

import numpy as np

from mindmap.images import check_rgb

_RIGID_TOL = 1e-4  # rotation orthonormality / determinant tolerance (float32 poses pass)


def _array(name: str, value) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(value).__name__}")
    return value


def check_depth(depth) -> np.ndarray:
    """(H,W) floating metres; returns it as float32 (a view when it already is)."""
    depth = _array("depth", depth)
    if depth.ndim != 2 or depth.shape[0] < 1 or depth.shape[1] < 1:
        raise ValueError(f"depth: expected shape (H, W), got {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth: expected a float32 array in metres, got dtype {depth.dtype}")
    return np.ascontiguousarray(depth, dtype=np.float32)


def check_rgb_like_depth(rgb, shape: tuple[int, int]) -> np.ndarray:
    """(H,W,3) uint8 with (H,W) the depth image's `shape`; a size mismatch names both images."""
    rgb = check_rgb(rgb, batched=False)
    if rgb.shape[:2] != shape:
        raise ValueError(f"depth and rgb differ in size: depth {shape}, rgb {rgb.shape}; expected depth (H, W) "
                         "and rgb (H, W, 3) of the same image")
    return np.ascontiguousarray(rgb)


def check_features(features, shape: tuple[int, int], feature_dim: int) -> np.ndarray:
    """(h,w,F) floating with h <= H, w <= W and F == the map's feature_dim; returns float32."""
    features = _array("features", features)
    if features.ndim != 3:
        raise ValueError(f"features: expected shape (h, w, {feature_dim}), got {features.shape}")
    h, w, f = features.shape
    if f != feature_dim:
        raise ValueError(f"features: expected {feature_dim} channels (the map's feature_dim), got {f}")
    if not (1 <= h <= shape[0] and 1 <= w <= shape[1]):
        raise ValueError(f"features: expected a resolution up to the image's {shape}, got {(h, w)}")
    if not np.issubdtype(features.dtype, np.floating):
        raise ValueError(f"features: expected a float32 array, got dtype {features.dtype}")
    return np.ascontiguousarray(features, dtype=np.float32)


def check_intrinsics(intrinsics) -> np.ndarray:
    """3x3 pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]] in pixels with fx, fy > 0."""
    k = np.asarray(_array("intrinsics", intrinsics), dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"intrinsics: expected a 3x3 matrix, got shape {k.shape}")
    if not np.isfinite(k).all():
        raise ValueError("intrinsics: expected finite values")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise ValueError(f"intrinsics: expected positive focal lengths, got fx={k[0, 0]}, fy={k[1, 1]}")
    return k


def check_pose(cam_to_world) -> np.ndarray:
    """4x4 rigid camera-to-world transform (rotation orthonormal, det +1, last row 0 0 0 1)."""
    t = np.asarray(_array("cam_to_world", cam_to_world), dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"cam_to_world: expected a 4x4 matrix, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError("cam_to_world: expected finite values")
    r = t[:3, :3]
    if (not np.allclose(t[3], [0, 0, 0, 1], atol=_RIGID_TOL)
            or not np.allclose(r.T @ r, np.eye(3), atol=_RIGID_TOL) or np.linalg.det(r) < 0):
        raise ValueError("cam_to_world: expected a rigid transform (orthonormal rotation with "
                         "det +1, last row [0, 0, 0, 1])")
    return t


def check_mask(mask, shape: tuple[int, int]) -> np.ndarray | None:
    if mask is None:
        return None
    mask = _array("mask", mask)
    if mask.shape != shape or mask.dtype != np.bool_:
        raise ValueError(f"mask: expected a bool array of shape {shape}, got {mask.dtype} {mask.shape}")
    return mask

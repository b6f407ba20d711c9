"""PLY export of featurized vertices, coloured by RGB or by a 3-component PCA of the features."""
from __future__ import annotations

import numpy as np
import open3d as o3d


def pca_colors(feats: np.ndarray) -> np.ndarray:
    """(N,F) features -> (N,3) colours in [0,1]: the first three principal components, each
    stretched between its 1st and 99th percentile (robust to outliers)."""
    n = len(feats)
    if n == 0:
        return np.zeros((0, 3))
    centred = feats.astype(np.float64) - feats.mean(axis=0)
    _, _, vt = np.linalg.svd(centred[:: max(1, n // 20000)], full_matrices=False)  # subsample: speed
    proj = centred @ vt[:3].T
    proj = np.pad(proj, ((0, 0), (0, 3 - proj.shape[1])))           # F < 3 or rank < 3
    lo, hi = np.percentile(proj, 1, axis=0), np.percentile(proj, 99, axis=0)
    return np.clip((proj - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0, 1.0)


def write_point_cloud(path, verts, feats, colors, color: str) -> None:
    """Write verts (N,3) as a PLY point cloud with colours from `colors` (N,3) in [0,1] ("rgb")
    or from PCA of feats ("pca")."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(verts, np.float64)))
    rgb = pca_colors(feats) if color == "pca" else np.asarray(colors, np.float64)
    cloud.colors = o3d.utility.Vector3dVector(rgb.reshape(-1, 3))
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise OSError(f"could not write {path}")

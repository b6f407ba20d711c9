"""PCA projection of features to `features.dim` channels, fit once per task on training frames.

The paper names per-voxel storage of full VFM features as its main memory cost; projecting
384-d DINOv2 features to e.g. 64 channels before fusion cuts it 6x.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class PCA:
    """mean (C,), components (dim, C) orthonormal rows, variance (dim,) explained per component;
    all float32. Sign convention: each component's largest-magnitude coefficient is positive."""

    mean: np.ndarray
    components: np.ndarray
    variance: np.ndarray

    @property
    def dim(self) -> int:
        return self.components.shape[0]

    @property
    def input_dim(self) -> int:
        return self.components.shape[1]

    @classmethod
    def fit(cls, features: np.ndarray, dim: int) -> "PCA":
        """Fit on `features` (N, C) (any float dtype); float64 covariance + eigh, deterministic.

        Memory is 8*N*C bytes: subsample N to ~1e5 feature pixels for a whole task's frames.
        """
        x = np.asarray(features)
        if x.ndim != 2 or x.shape[0] < 2:
            raise ValueError(f"features: expected shape (N >= 2, C), got {x.shape}")
        if not 1 <= dim <= x.shape[1]:
            raise ValueError(f"dim={dim}: must be in [1, C={x.shape[1]}]")
        x = x.astype(np.float64)
        if not np.isfinite(x).all():
            raise ValueError("features: contains NaN or inf")
        mean = x.mean(0)
        centred = x - mean
        cov = centred.T @ centred / (len(x) - 1)  # (C, C): cheaper than an SVD of (N, C) for N >> C
        values, vectors = np.linalg.eigh(cov)
        order = np.argsort(values)[::-1][:dim]
        comps = vectors[:, order].T
        pivot = np.abs(comps).argmax(1)
        comps *= np.sign(comps[np.arange(dim), pivot])[:, None]  # eigh's signs are arbitrary
        return cls(mean.astype(np.float32), comps.astype(np.float32),
                   np.maximum(values[order], 0).astype(np.float32))

    def transform(self, features: np.ndarray) -> np.ndarray:
        """(..., C) -> (..., dim) float32."""
        x = np.asarray(features, dtype=np.float32)
        if x.shape[-1] != self.input_dim:
            raise ValueError(f"features: last axis must be C={self.input_dim}, got shape {x.shape}")
        return (x - self.mean) @ self.components.T

    def inverse_transform(self, projected: np.ndarray) -> np.ndarray:
        """(..., dim) -> (..., C) float32: the reconstruction in the original feature space."""
        y = np.asarray(projected, dtype=np.float32)
        if y.shape[-1] != self.dim:
            raise ValueError(f"projected: last axis must be dim={self.dim}, got shape {y.shape}")
        return y @ self.components + self.mean

    def save(self, path: str | Path) -> Path:
        """Write mean/components/variance to `path` (.npz), atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, mean=self.mean, components=self.components, variance=self.variance)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "PCA":
        with np.load(path) as data:
            return cls(data["mean"], data["components"], data["variance"])


def fit(features: np.ndarray, dim: int) -> PCA:
    """Module-level alias of `PCA.fit`."""
    return PCA.fit(features, dim)

"""Frozen per-pixel feature extractors (config `features.extractor`) and the PCA reduction.

Interface shared by every extractor (see `FeatureExtractor`):
    extract(rgb: uint8 ndarray (B, H, W, 3)) -> float32 ndarray (B, h, w, C)
with h = w = input_size // stride whatever H x W is (the image is resized to input_size x
input_size inside). Feature pixel (i, j) of an H x W image covers the image pixel centre
((j + 0.5) * W / w, (i + 0.5) * H / h)  (x, y in pixels); see `feature_pixel_centres`.
"""
from __future__ import annotations

from mindmap.features import dinov2, radio, rgb  # noqa: F401  each registers its extractor in EXTRACTORS
from mindmap.features.base import FeatureExtractor, feature_pixel_centres, make_extractor, to_input_tensor
from mindmap.features.pca import PCA

__all__ = ["FeatureExtractor", "PCA", "feature_pixel_centres", "make_extractor", "to_input_tensor"]

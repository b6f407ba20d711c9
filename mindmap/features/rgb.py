"""The "no VFM" ablation: a feature pixel's feature is its mean RGB colour in [0, 1] (C = 3).

Stride choice: 14, the DINOv2 patch size, so at the same `input_size` this extractor gives
exactly the dinov2_vits14 grid (input_size/14 squared) and the RGB-D tokens, the fused
reconstruction and the model's context length stay the same; only the feature content changes,
which is what the ablation is meant to isolate. Full resolution would give 196x more RGB-D
tokens and a different fusion footprint, confounding "no semantics" with "more, finer points".
Each feature pixel is the mean of its 14x14 patch (antialiased resize, then average pooling).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mindmap.features.base import FeatureExtractor, to_input_tensor
from mindmap.registry import EXTRACTORS


@EXTRACTORS.register("rgb")
class RGBExtractor(FeatureExtractor):
    """uint8 (B, H, W, 3) -> float32 (B, s/14, s/14, 3) patch-mean colour in [0, 1], s = input_size."""

    name, stride, dim = "rgb", 14, 3

    def _forward(self, rgb: np.ndarray) -> torch.Tensor:
        x = to_input_tensor(rgb, self.input_size, normalize=False, device=self.device)
        return F.avg_pool2d(x, self.stride).permute(0, 2, 3, 1).contiguous()

"""The one check of an RGB image argument, shared by feature extraction (batches) and reconstruction (one frame)."""
from __future__ import annotations

import numpy as np


def check_rgb(rgb, batched: bool) -> np.ndarray:
    """A uint8 ndarray of shape (B, H, W, 3) when batched, else (H, W, 3); ValueError naming `rgb` otherwise."""
    shape = "(B, H, W, 3)" if batched else "(H, W, 3)"
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"rgb: expected a numpy uint8 array {shape}, got {type(rgb).__name__}")
    if rgb.ndim != 3 + batched or rgb.shape[-1] != 3 or min(rgb.shape[-3:-1]) < 1:
        raise ValueError(f"rgb: expected shape {shape}, got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb: expected dtype uint8 {shape}, got {rgb.dtype}")
    return rgb

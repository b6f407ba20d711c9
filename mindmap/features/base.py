"""The extractor interface every feature extractor implements, input checks, and make_extractor."""
from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as F

from mindmap.config import FeaturesConfig
from mindmap.device import CPU, autocast
from mindmap.images import check_rgb
from mindmap.registry import EXTRACTORS

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def to_input_tensor(rgb: np.ndarray, size: int, normalize: bool, device: torch.device = CPU) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> float32 (B, 3, size, size) in [0, 1] (ImageNet-normalised if asked) on `device`.

    Antialiased bilinear resize so downscaling a large frame does not alias fine texture. The uint8 frames are
    what crosses to the device (a quarter of the float bytes).
    """
    x = torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    if normalize:
        mean = torch.tensor(IMAGENET_MEAN, device=device).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD, device=device).view(1, 3, 1, 1)
        x = (x - mean) / std
    return x


def feature_pixel_centres(h: int, w: int, height: int, width: int) -> np.ndarray:
    """Image-pixel (x, y) centres (h, w, 2) float32 of an h x w feature grid over a height x width image."""
    xs = (np.arange(w, dtype=np.float32) + 0.5) * (width / w)
    ys = (np.arange(h, dtype=np.float32) + 0.5) * (height / h)
    return np.stack(np.meshgrid(xs, ys), axis=-1)


class FeatureExtractor:
    """Base class. Subclasses set `stride` (input pixels per feature pixel) and `dim` (C)
    and implement `_forward(x uint8 (b, H, W, 3)) -> tensor (b, h, w, C) on self.device`.

    The model runs on `device` (runtime.device), under bf16 autocast when precision is bf16; features come back
    to the host as float32 numpy, once per chunk."""

    name: str = "base"
    stride: int = 1
    dim: int = 0

    def __init__(self, cfg: FeaturesConfig, device: torch.device = CPU, precision: str = "fp32"):
        self._check_input_size(cfg.input_size)
        if cfg.batch_size < 1:
            raise ValueError(f"batch_size={cfg.batch_size}: must be >= 1")
        self.device, self.precision = torch.device(device), precision
        self.cfg = cfg
        self.input_size = cfg.input_size
        self.batch_size = cfg.batch_size

    def _check_input_size(self, input_size: int) -> None:
        if input_size <= 0 or input_size % self.stride:
            raise ValueError(f"input_size={input_size}: must be a positive multiple of the "
                             f"{self.name} stride {self.stride}")

    def resized(self, input_size: int) -> FeatureExtractor:
        """The same model fed input_size x input_size images: a shallow copy, so the weights are shared."""
        self._check_input_size(input_size)
        other = copy.copy(self)
        other.cfg, other.input_size = replace(self.cfg, input_size=input_size), input_size
        return other

    @property
    def grid(self) -> tuple[int, int]:
        """(h, w) of the feature map for any input image."""
        n = self.input_size // self.stride
        return n, n

    def extract(self, rgb: np.ndarray) -> np.ndarray:
        """uint8 (B, H, W, 3) -> float32 (B, h, w, C), processed in chunks of `batch_size`."""
        check_rgb(rgb, batched=True)
        h, w = self.grid
        out = np.empty((rgb.shape[0], h, w, self.dim), dtype=np.float32)
        with torch.inference_mode(), autocast(self.device, self.precision):
            for start in range(0, rgb.shape[0], self.batch_size):
                chunk = rgb[start:start + self.batch_size]
                out[start:start + len(chunk)] = self._forward(chunk).float().cpu().numpy()
        return out

    __call__ = extract

    def _forward(self, rgb: np.ndarray) -> torch.Tensor:
        raise NotImplementedError


def make_extractor(cfg: FeaturesConfig, device: torch.device = CPU, precision: str = "fp32") -> FeatureExtractor:
    """Build the extractor named by `cfg.extractor` (RegistryError lists the known names) on `device`."""
    return EXTRACTORS.get(cfg.extractor)(cfg, device, precision)

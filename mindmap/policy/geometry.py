"""Rotation conversions. Quaternions are w-x-y-z; "6D" is the first two columns of the rotation
matrix concatenated (column 0, then column 1), as in mindmap/data/sample.py. All functions
broadcast over leading dimensions.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) w-x-y-z quaternion (normalised here) -> (..., 3, 3) rotation matrix."""
    w, x, y, z = F.normalize(quat, dim=-1).unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(quat.shape[:-1] + (3, 3))


def matrix_to_quat(matrix: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrix -> (..., 4) unit w-x-y-z quaternion with w >= 0.

    Shepperd's method: build the quaternion from whichever of w, x, y, z is largest, which keeps
    the division well conditioned for every rotation (including 180 degree ones).
    """
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = torch.stack([  # 4 * (w, x, y, z) ** 2 for the four choices of pivot
        1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    pivot = candidates.argmax(-1, keepdim=True)
    r = torch.sqrt(candidates.clamp_min(1e-12))  # 2 * |component| for each choice
    a, b, c = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    d, e, f = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    options = torch.stack([  # (..., pivot, wxyz), each row scaled by 2 * pivot component
        torch.stack([r[..., 0], a / r[..., 0], b / r[..., 0], c / r[..., 0]], -1),
        torch.stack([a / r[..., 1], r[..., 1], d / r[..., 1], e / r[..., 1]], -1),
        torch.stack([b / r[..., 2], d / r[..., 2], r[..., 2], f / r[..., 2]], -1),
        torch.stack([c / r[..., 3], e / r[..., 3], f / r[..., 3], r[..., 3]], -1),
    ], -2)
    quat = torch.gather(options, -2, pivot[..., None].expand(pivot.shape + (4,))).squeeze(-2) / 2
    quat = F.normalize(quat, dim=-1)
    return torch.where(quat[..., :1] < 0, -quat, quat)


def matrix_to_rot6d(matrix: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): column 0 then column 1."""
    return torch.cat([matrix[..., :, 0], matrix[..., :, 1]], dim=-1)


def rot6d_to_matrix(rot6d: torch.Tensor) -> torch.Tensor:
    """(..., 6) any two (non-parallel) 3-vectors -> (..., 3, 3) rotation by Gram-Schmidt."""
    a1, a2 = rot6d[..., :3], rot6d[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def quat_to_rot6d(quat: torch.Tensor) -> torch.Tensor:
    return matrix_to_rot6d(quat_to_matrix(quat))


def rot6d_to_quat(rot6d: torch.Tensor) -> torch.Tensor:
    return matrix_to_quat(rot6d_to_matrix(rot6d))


def rotation_angle_between(m1: torch.Tensor, m2: torch.Tensor) -> torch.Tensor:
    """Geodesic angle in radians between (..., 3, 3) rotations."""
    trace = (m1.transpose(-1, -2) @ m2).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.acos(((trace - 1) / 2).clamp(-1.0, 1.0))

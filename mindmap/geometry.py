"""Rotations, poses, camera look-at and back-projection, once for the whole project (numpy, float64).

Conventions: world metres, z up; quaternions w-x-y-z; rotation matrices act on column vectors; a camera pose is
camera-to-world with OpenCV axes (x right, y down, z forward). MuJoCo cameras look along their -z with y up
(OpenGL axes): mujoco_camera_rotation converts.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_wxyz_from_mat(mat: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(np.asarray(mat, dtype=np.float64).reshape(3, 3)).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q  # canonical hemisphere: stored quaternions compare easily


def yaw_from_quat_wxyz(q) -> float:
    """Heading (rad) of the rotated x axis in the world xy plane: the yaw of a body upright or upside down."""
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def mat_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def rotvec_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_rotvec()


def angle_between_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Geodesic angle between two w-x-y-z quaternions, degrees."""
    d = abs(float(np.dot(q1 / np.linalg.norm(q1), q2 / np.linalg.norm(q2))))
    return float(np.degrees(2.0 * np.arccos(min(1.0, d))))


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 camera-to-world pose (OpenCV axes) of a camera at `eye` looking at `target`, image up along `up`."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward], axis=1)
    pose[:3, 3] = eye
    return pose


def mujoco_camera_rotation(cam_to_world: np.ndarray) -> np.ndarray:
    """The 3x3 world rotation of a MuJoCo camera (columns: right, up, back) with the pose's OpenCV axes."""
    return np.asarray(cam_to_world)[:3, :3] * np.array([1.0, -1.0, -1.0])


def pixels_to_world(u, v, z, intrinsics: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """World points (N,3) of image points (u right, v down; OpenCV: integer u, v = a pixel's centre) at z-depth z
    metres, through the 3x3 intrinsics and the camera-to-world pose (OpenCV camera axes)."""
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    cam = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z, np.ones_like(z)], axis=-1)
    return (cam @ cam_to_world.T)[:, :3]

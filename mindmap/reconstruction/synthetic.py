"""Analytic scenes (a ground plane plus axis-aligned boxes) ray-cast to metric depth in numpy.

Used by the reconstruction tests and benchmark: the true surface is known exactly, so accuracy
can be measured without a simulator. World frame: z up, metres. Cameras use OpenCV axes
(x right, y down, z forward); poses are 4x4 camera-to-world; depth is z-depth in metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [lo, hi] in world metres."""
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """The plane z = plane_z (None: no plane) plus boxes; surface id 0 is the plane, i+1 box i."""
    plane_z: float | None = 0.0
    boxes: tuple[Box, ...] = field(default_factory=tuple)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance (metres) from world points (N,3) to the nearest scene surface."""
        best = np.full(len(points), np.inf)
        if self.plane_z is not None:
            best = np.abs(points[:, 2] - self.plane_z)
        for box in self.boxes:
            lo, hi = np.asarray(box.lo), np.asarray(box.hi)
            outside = np.linalg.norm(np.maximum(np.maximum(lo - points, points - hi), 0.0), axis=1)
            inside = np.min(np.minimum(points - lo, hi - points), axis=1)
            best = np.minimum(best, np.where(inside > 0, inside, outside))
        return best


def intrinsics_matrix(width: int, height: int, fovy_deg: float = 45.0) -> np.ndarray:
    """Pinhole 3x3 intrinsics with square pixels and the principal point at the image centre."""
    f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], dtype=np.float64)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 camera-to-world pose (OpenCV axes) of a camera at `eye` looking at `target`."""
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


def render(scene: Scene, intrinsics: np.ndarray, cam_to_world: np.ndarray, width: int, height: int):
    """Ray-cast `scene`; returns depth (H,W) float32 z-depth metres (0 = miss), surface id (H,W) int
    (-1 = miss) and world hit points (H,W,3) float64."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays_cam = np.stack([(u - intrinsics[0, 2]) / intrinsics[0, 0],
                         (v - intrinsics[1, 2]) / intrinsics[1, 1], np.ones_like(u, float)], -1)
    # Directions scaled so camera z = 1: the ray parameter t is then exactly the z-depth.
    dirs = rays_cam.reshape(-1, 3) @ cam_to_world[:3, :3].T
    origin = cam_to_world[:3, 3]
    t_best = np.full(len(dirs), np.inf)
    ids = np.full(len(dirs), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        if scene.plane_z is not None:
            t = (scene.plane_z - origin[2]) / dirs[:, 2]
            hit = np.isfinite(t) & (t > 0)
            t_best[hit], ids[hit] = t[hit], 0
        for i, box in enumerate(scene.boxes):
            t0 = (np.asarray(box.lo) - origin) / dirs
            t1 = (np.asarray(box.hi) - origin) / dirs
            t_near = np.nanmax(np.minimum(t0, t1), axis=1)
            t_far = np.nanmin(np.maximum(t0, t1), axis=1)
            hit = (t_near <= t_far) & (t_near > 0) & (t_near < t_best)
            t_best[hit], ids[hit] = t_near[hit], i + 1
    hit = np.isfinite(t_best)
    depth = np.where(hit, t_best, 0.0).reshape(height, width).astype(np.float32)
    points = (origin + dirs * np.where(hit, t_best, 0.0)[:, None]).reshape(height, width, 3)
    return depth, ids.reshape(height, width), points


def orbit_poses(n: int, radius: float = 0.9, height: float = 0.7, target=(0.0, 0.0, 0.05),
                sweep_deg: float = 90.0, start_deg: float = -45.0) -> list[np.ndarray]:
    """`n` camera-to-world poses on an arc around `target` (a camera moving around a table)."""
    angles = np.deg2rad(start_deg + sweep_deg * np.arange(n) / max(n - 1, 1))
    return [look_at((radius * np.cos(a), radius * np.sin(a), height), target) for a in angles]


def table_scene() -> Scene:
    """A table top at z = 0 with three boxes of a few centimetres: a small manipulation scene."""
    return Scene(plane_z=0.0, boxes=(
        Box((-0.10, -0.05, 0.0), (-0.02, 0.03, 0.08)),
        Box((0.05, 0.05, 0.0), (0.12, 0.15, 0.05)),
        Box((0.02, -0.20, 0.0), (0.20, -0.12, 0.12)),
    ))


def tabletop_scene() -> Scene:
    """A finite 1.0 x 0.8 m table (top at z = 0) over a floor at z = -0.75, with three boxes."""
    return Scene(plane_z=-0.75, boxes=(Box((-0.5, -0.4, -0.05), (0.5, 0.4, 0.0)),) + table_scene().boxes)

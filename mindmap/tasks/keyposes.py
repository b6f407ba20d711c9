"""Keypose discovery from dense trajectories (teleoperation data without expert keyposes).

Rules (the paper's training section; docs/reproducing.md): the first and the last frame; gripper open/close events (the last
frame before the closedness flips, the first frame after it, plus frames +-`around` of them); the
highest point of each end effector between consecutive gripper events (the top of the lift/carry);
head-turn extremes (local extrema of head yaw that turn by at least `min_yaw_turn` radians).
Inputs are per-frame arrays in the demo-file conventions: eef_pos (T,E,3) world metres,
closedness (T,E) in [0,1], head_yaw (T,) radians or None. Output: sorted unique frame indices.
"""
from __future__ import annotations

import numpy as np


def gripper_events(closedness: np.ndarray, threshold: float = 0.5) -> list[int]:
    """Frames t where any end effector's binarised closedness differs from frame t-1."""
    closed = np.asarray(closedness).reshape(len(closedness), -1) >= threshold
    flips = np.any(closed[1:] != closed[:-1], axis=1)
    return [int(t) + 1 for t in np.flatnonzero(flips)]


def highest_points(eef_pos: np.ndarray, boundaries: list[int], min_rise: float = 0.02) -> list[int]:
    """Per segment between consecutive boundaries, the frame of each end effector's maximum height,
    kept only if it rises at least `min_rise` metres above the segment's start and end (a real top)."""
    pos = np.asarray(eef_pos).reshape(len(eef_pos), -1, 3)
    out = []
    for a, b in zip(boundaries[:-1], boundaries[1:]):
        if b - a < 2:
            continue
        for e in range(pos.shape[1]):
            z = pos[a:b + 1, e, 2]
            k = int(np.argmax(z))
            if z[k] - max(z[0], z[-1]) >= min_rise or (0 < k < len(z) - 1 and z[k] - min(z[0], z[-1]) >= min_rise):
                out.append(a + k)
    return out


def yaw_extremes(head_yaw: np.ndarray, min_turn: float) -> list[int]:
    """Head-turn extremes: running extremes of yaw confirmed by a turn back of >= min_turn radians,
    plus the final extreme (the head turned and stayed). Hysteresis ignores jitter below min_turn."""
    yaw = np.unwrap(np.asarray(head_yaw, dtype=np.float64))
    out, ext, direction = [], 0, 0
    for t in range(1, len(yaw)):
        if direction == 0:
            if abs(yaw[t] - yaw[0]) >= min_turn:
                direction, ext = int(np.sign(yaw[t] - yaw[0])), t
        elif direction * (yaw[t] - yaw[ext]) > 0:
            ext = t  # still turning the same way: the extreme moves on
        elif direction * (yaw[ext] - yaw[t]) >= min_turn:
            out.append(ext)
            direction, ext = -direction, t
    if direction != 0:
        out.append(ext)
    return out


def discover_keyposes(eef_pos: np.ndarray, closedness: np.ndarray, head_yaw: np.ndarray | None = None,
                      around: int = 0, min_rise: float = 0.02, min_yaw_turn: float = np.radians(10)) -> list[int]:
    """Keypose frame indices of one dense trajectory (see the module docstring)."""
    n = len(closedness)
    if n == 0:
        return []
    frames = {0, n - 1}
    events = gripper_events(closedness)
    for t in events:
        for f in (t - 1, t):
            frames.update(f + d for d in range(-around, around + 1))
    bounds = sorted({0, n - 1, *[t - 1 for t in events], *events})
    frames.update(highest_points(eef_pos, bounds, min_rise))
    if head_yaw is not None:
        frames.update(yaw_extremes(head_yaw, min_yaw_turn))
    return sorted(f for f in frames if 0 <= f < n)

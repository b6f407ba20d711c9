"""Simple objects from robosuite's CompositeObject (geoms in one body): open-top bin, mug.

Local frames: origin at the bounding-box centre, z up; sizes are half-extents in metres. Usable by any
task (the humanoid tasks may import open_bin for boxes).
"""
from __future__ import annotations

MUG_RADIUS = 0.028      # metres
MUG_HALF_HEIGHT = 0.04
HANDLE_REACH = 0.024    # how far the handle sticks out beyond the body along local +x


def open_bin(name: str, inner_half=(0.08, 0.10), wall_height=0.08, thickness=0.01,
             rgba=(0.55, 0.4, 0.25, 1.0), fixed: bool = True):
    """Open-top box: a floor plate and four walls. inner_half = inner half-extents (x, y); origin at the
    box centre (floor bottom at z = -half height). fixed=True: no joint (welded where it is placed)."""
    from robosuite.models.objects import CompositeObject
    ix, iy = inner_half
    hz = wall_height / 2
    ox, oy = ix + thickness, iy + thickness          # outer half extents
    t2 = thickness / 2
    sizes = [(ox, oy, t2),                           # floor
             (t2, oy, hz), (t2, oy, hz),             # walls at -x, +x
             (ix, t2, hz), (ix, t2, hz)]             # walls at -y, +y
    locs = [(0, 0, -hz + t2), (-ox + t2, 0, 0), (ox - t2, 0, 0), (0, -oy + t2, 0), (0, oy - t2, 0)]
    return CompositeObject(name=name, total_size=(ox, oy, hz), geom_types=["box"] * 5, geom_sizes=sizes,
                           geom_locations=locs, geom_names=["floor", "wx0", "wx1", "wy0", "wy1"],
                           rgba=rgba, density=500.0, locations_relative_to_center=True,
                           joints=None if fixed else "default", obj_types="all")


def mug(name: str, rgba=(0.9, 0.9, 0.85, 1.0), density: float = 150.0):
    """A mug: a solid cylinder body plus a C-shaped handle on local +x; free joint."""
    from robosuite.models.objects import CompositeObject
    r, hz = MUG_RADIUS, MUG_HALF_HEIGHT
    hx = r + HANDLE_REACH
    cx = (r + hx) / 2 - 0.003                        # connectors overlap the body slightly
    total = ((r + hx) / 2 + 0.0, r, hz)
    shift = -(hx - r) / 2                            # bounding box centre sits between body and handle
    types = ["cylinder", "box", "box", "box"]
    sizes = [(r, hz), (0.005, 0.005, 0.022), ((hx - r) / 2 + 0.003, 0.005, 0.005), ((hx - r) / 2 + 0.003, 0.005, 0.005)]
    locs = [(shift, 0, 0), (shift + hx - 0.005, 0, 0), (shift + cx, 0, 0.017), (shift + cx, 0, -0.017)]
    return CompositeObject(name=name, total_size=total, geom_types=types, geom_sizes=sizes, geom_locations=locs,
                           geom_names=["body", "handle", "top", "bottom"], rgba=rgba, density=density,
                           geom_frictions=[(1.5, 0.01, 1e-4)] * 4, locations_relative_to_center=True,
                           obj_types="all")


def mug_body_offset() -> float:
    """x offset (local frame) from the mug object's origin (bounding-box centre) to the body's axis."""
    return -HANDLE_REACH / 2

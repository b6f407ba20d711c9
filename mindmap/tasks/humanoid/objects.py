"""Scene objects of the humanoid tasks: static boxes and open-top boxes (robosuite MJCF objects, metres)."""
from __future__ import annotations


def fixed_box(name: str, half_size, rgba, friction=(1.0, 5e-3, 1e-4)):
    """A static (jointless) box; placed per episode through model.body_pos."""
    from robosuite.models.objects import BoxObject
    return BoxObject(name=name, size=list(half_size), rgba=list(rgba), joints=None, friction=friction,
                     obj_type="all")


def open_box(name: str, inner_half: float, height: float, wall: float, rgba, joints=None):
    """A square open-top box (bottom + 4 walls) as one composite body; origin at the box centre."""
    from robosuite.models.objects import CompositeObject
    h = inner_half + wall
    sizes = [[h, h, wall / 2], [wall / 2, h, height / 2], [wall / 2, h, height / 2],
             [inner_half, wall / 2, height / 2], [inner_half, wall / 2, height / 2]]
    z0 = -height / 2
    locs = [[0, 0, z0 + wall / 2], [-h + wall / 2, 0, 0], [h - wall / 2, 0, 0],
            [0, -h + wall / 2, 0], [0, h - wall / 2, 0]]
    return CompositeObject(name=name, total_size=[h, h, height / 2], geom_types=["box"] * 5,
                           geom_sizes=sizes, geom_locations=locs, geom_names=[f"g{i}" for i in range(5)],
                           geom_rgbas=[list(rgba)] * 5, geom_frictions=[[1.0, 5e-3, 1e-4]] * 5,
                           locations_relative_to_center=True, joints=joints, density=500.0)

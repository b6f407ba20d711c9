"""stick_in_bin: put a candlestick (a cylinder on a disc) from the table into a bin placed beside the robot.

Scene (world metres, robot pelvis at the origin facing +x): a table in front (top at TABLE_TOP), the
candlestick standing on it near the centre line, and one open bin on a pedestal at a random azimuth
(BIN_AZ_DEG, left or right) and radius around the robot. Memory: with the head straight ahead the bin
is outside the head camera's view; the expert scans (head left, head right), grasps with the hand on
the bin's side, then transports with the head straight ahead (bin not in view) and drops it in.
Cue (cue_mask / memory check): the bin.
"""
from __future__ import annotations

import numpy as np

from mindmap.tasks import get_task
from mindmap.tasks.humanoid.expert import HumanoidExpert
from mindmap.tasks.humanoid.gr1 import Gr1TaskEnv
from mindmap.tasks.humanoid.objects import fixed_box, open_box

TABLE_TOP = 1.04                       # metres
TABLE_CENTRE = (0.44, 0.0)             # table centre (x, y)
TABLE_HALF = (0.14, 0.22)              # half extents (x, y)
STICK_R, STICK_HALF = 0.017, 0.10      # candle cylinder radius and half length
DISC_R, DISC_HALF = 0.035, 0.006       # candlestick foot
GRASP_Z = 0.06                         # grasp height above the table top, metres
# v2: the pick aims this far behind the stick's axis (world -x, toward the robot). At the v1 aim a pick 1 cm too
# far forward knocked the stick over in 3 of 8 seeds; with this margin 2 cm errors fail 1 of 8
# (results/grasp_tolerance/), which a learned policy's ~1-2 cm grasp error needs.
GRASP_BACK = 0.025
STICK_X, STICK_Y = (0.34, 0.37), (-0.03, 0.03)
BIN_INNER, BIN_H, BIN_WALL = 0.14, 0.10, 0.01    # inner half width, height, wall thickness
BIN_TOP = 1.00                         # rim height
PEDESTAL_HALF = 0.16
BIN_AZ_DEG = (60.0, 100.0)             # |azimuth| range of the bin centre, degrees
BIN_R = (0.52, 0.58)                   # radius range of the bin centre, metres
SCAN_YAW = np.radians(80.0)


def sample_bin_place(rng: np.random.Generator) -> tuple[np.ndarray, str]:
    """The bin centre (x, y world metres) and side ("left": +y) an episode draws; the first draws of its rng."""
    side = rng.choice([-1.0, 1.0])
    az = side * np.radians(rng.uniform(*BIN_AZ_DEG))
    r = rng.uniform(*BIN_R)
    return np.array([r * np.cos(az), r * np.sin(az)]), "left" if side > 0 else "right"


class StickInBinEnv(Gr1TaskEnv):
    def build_objects(self) -> list:
        from robosuite.models.objects import CompositeObject
        self.table = fixed_box("table", [TABLE_HALF[0], TABLE_HALF[1], TABLE_TOP / 2], (0.55, 0.4, 0.3, 1))
        self.pedestal = fixed_box("pedestal", [PEDESTAL_HALF, PEDESTAL_HALF, (BIN_TOP - BIN_H) / 2], (0.5, 0.5, 0.55, 1))
        self.bin = open_box("bin", BIN_INNER, BIN_H, BIN_WALL, (0.15, 0.45, 0.8, 1))
        total = [DISC_R, DISC_R, DISC_HALF + STICK_HALF]
        self.stick = CompositeObject(
            name="stick", total_size=total, geom_types=["cylinder", "cylinder"],
            geom_sizes=[[DISC_R, DISC_HALF], [STICK_R, STICK_HALF]],
            geom_locations=[[0, 0, -total[2] + DISC_HALF], [0, 0, -total[2] + 2 * DISC_HALF + STICK_HALF]],
            geom_names=["foot", "candle"], geom_rgbas=[[0.75, 0.6, 0.2, 1], [0.95, 0.92, 0.8, 1]],
            geom_frictions=[[1.5, 5e-3, 1e-4]] * 2, locations_relative_to_center=True, density=400.0)
        return [self.table, self.pedestal, self.bin, self.stick]

    def _set_static(self, obj, pos) -> None:
        self.sim.model.body_pos[self.body_id(obj.root_body)] = np.asarray(pos, float)

    def place_objects(self, rng: np.random.Generator) -> None:
        self._set_static(self.table, [TABLE_CENTRE[0], TABLE_CENTRE[1], TABLE_TOP / 2])
        c, self.side = sample_bin_place(rng)
        self.bin_centre = np.array([c[0], c[1], BIN_TOP - BIN_H / 2])
        self._set_static(self.pedestal, [c[0], c[1], (BIN_TOP - BIN_H) / 2])
        self._set_static(self.bin, self.bin_centre)
        p = [rng.uniform(*STICK_X), rng.uniform(*STICK_Y), TABLE_TOP + DISC_HALF + STICK_HALF + 0.001]
        self.set_free_pose(self.stick, p)

    def cue_body_names(self) -> list[str]:
        return [self.bin.root_body]

    def stick_pos(self) -> np.ndarray:
        return self.body_pos(self.stick.root_body)

    def in_bin(self) -> bool:
        d = self.stick_pos() - self.bin_centre
        return bool(np.all(np.abs(d[:2]) < BIN_INNER) and self.stick_pos()[2] < BIN_TOP + 0.05)

    def held(self) -> bool:
        return self.holding(self.stick)  # since success_version 2 (mindmap.tasks), a closed hand touching it counts

    def success(self) -> bool:
        return self.in_bin() and not self.held()

    def failure_reason(self) -> str | None:
        if self.success():
            return None
        z = self.stick_pos()[2]
        if self.held():
            return "still_held"
        if abs(z - (TABLE_TOP + DISC_HALF + STICK_HALF)) < 0.02 and self._on_table():
            return "not_picked"
        return "dropped_object"

    def _on_table(self) -> bool:
        p = self.stick_pos()
        return bool(abs(p[0] - TABLE_CENTRE[0]) < TABLE_HALF[0] and abs(p[1] - TABLE_CENTRE[1]) < TABLE_HALF[1])


class StickInBinExpert(HumanoidExpert):
    """Scan left and right, pick with the hand on the bin's side, carry (head ahead), drop in."""

    def plan(self):
        env: StickInBinEnv = self.env
        yield from self.scan([SCAN_YAW, -SCAN_YAW])
        axis = env.stick_pos().copy()
        axis[0] -= GRASP_BACK
        axis[2] = TABLE_TOP + GRASP_Z
        yield from self.pick(env.side, axis)
        target = env.bin_centre.copy()
        target[2] = BIN_TOP
        yield from self.carry_to(env.side, target, carry_z=TABLE_TOP + GRASP_Z + 0.12 + 0.03,
                                 drop_dz=GRASP_Z - 0.02)  # stick foot 2 cm below the rim


ENV_CLASS = StickInBinEnv


def make_env(task_cfg) -> StickInBinEnv:
    return StickInBinEnv(get_task("stick_in_bin"), task_cfg)


def make_expert(env: StickInBinEnv) -> StickInBinExpert:
    return StickInBinExpert(env)

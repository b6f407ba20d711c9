"""drill_in_box: pick a drill from the table in front and put it into the one OPEN box of four.

Scene (world metres, robot pelvis at the origin facing +x): a table in front (top at TABLE_TOP) with a
drill-shaped composite standing on it (battery block, tall vertical handle, horizontal body + chuck);
four boxes on pedestals beside the robot at azimuths +-BOX_AZ_DEG (two left, two right); three carry a
lid, which one is open is random (seeded). Memory: with the head straight ahead no box is in the head
camera's view; the expert scans (head left, head right), grasps the handle with the hand on the open
box's side, and transports with the head straight ahead (open box not in view), then drops it in.
Cue (cue_mask / memory check): the open box.
"""
from __future__ import annotations

import numpy as np

from mindmap.geometry import mat_from_quat_wxyz, yaw_from_quat_wxyz
from mindmap.tasks import get_task
from mindmap.tasks.humanoid.expert import GRASP_YAW, HumanoidExpert
from mindmap.tasks.humanoid.gr1 import Gr1TaskEnv
from mindmap.tasks.humanoid.objects import fixed_box, open_box

TABLE_TOP = 1.04                       # metres
TABLE_CENTRE, TABLE_HALF = (0.44, 0.0), (0.14, 0.22)
BATTERY_HALF = (0.05, 0.035, 0.03)     # drill foot (box half extents)
HANDLE_R, HANDLE_HALF = 0.017, 0.095   # tall handle: the open hand's thumb must pass under the body
BODY_R, BODY_HALF, BODY_DX = 0.022, 0.06, 0.025  # body cylinder along the drill's x, offset forward
CHUCK_R, CHUCK_HALF = 0.010, 0.015
GRASP_Z = 0.10                         # grasp point on the handle axis above the drill's bottom
DRILL_X, DRILL_Y = (0.34, 0.37), (-0.03, 0.03)
BOX_INNER, BOX_H, BOX_WALL = 0.14, 0.10, 0.01
BOX_TOP = 1.00                         # rim height
LID_HALF_T = 0.008
PEDESTAL_HALF = 0.13
BOX_AZ_DEG = (62.0, 100.0)             # |azimuth| of the box centres, degrees (jittered by +-2)
BOX_R = 0.55                           # radius of the box centres (jittered by +-0.02), metres
SCAN_YAW = np.radians(80.0)
FAR = (5.0, 5.0, -1.0)                 # parking spot of the open box's lid
BOX_RGBA, LID_RGBA = (0.72, 0.55, 0.35, 1), (0.55, 0.38, 0.22, 1)


def _drill(name: str):
    from robosuite.models.objects import CompositeObject
    hb = BATTERY_HALF
    z_bat, z_handle = hb[2], 2 * hb[2] + HANDLE_HALF
    z_body = 2 * hb[2] + 2 * HANDLE_HALF + BODY_R
    top = z_body + BODY_R
    xs = (-hb[0], BODY_DX + BODY_HALF + 2 * CHUCK_HALF)
    half = [(xs[1] - xs[0]) / 2, hb[1], top / 2]
    cx = (xs[0] + xs[1]) / 2  # bounding-box centre in the handle-axis frame
    along_x = [0.7071068, 0.0, 0.7071068, 0.0]  # cylinder axis z -> x
    locs = [[0 - cx, 0, z_bat - half[2]], [0 - cx, 0, z_handle - half[2]],
            [BODY_DX - cx, 0, z_body - half[2]], [BODY_DX + BODY_HALF + CHUCK_HALF - cx, 0, z_body - half[2]]]
    return CompositeObject(
        name=name, total_size=half, geom_types=["box", "cylinder", "cylinder", "cylinder"],
        geom_sizes=[list(hb), [HANDLE_R, HANDLE_HALF], [BODY_R, BODY_HALF], [CHUCK_R, CHUCK_HALF]],
        geom_locations=locs, geom_quats=[[1, 0, 0, 0], [1, 0, 0, 0], along_x, along_x],
        geom_names=["battery", "handle", "body", "chuck"],
        geom_rgbas=[[0.15, 0.15, 0.15, 1], [0.9, 0.45, 0.05, 1], [0.9, 0.45, 0.05, 1], [0.3, 0.3, 0.3, 1]],
        geom_frictions=[[1.5, 5e-3, 1e-4]] * 4, locations_relative_to_center=True, density=150.0), cx, half[2]


class DrillInBoxEnv(Gr1TaskEnv):
    def build_objects(self) -> list:
        self.table = fixed_box("table", [TABLE_HALF[0], TABLE_HALF[1], TABLE_TOP / 2], (0.55, 0.4, 0.3, 1))
        self.pedestals = [fixed_box(f"pedestal{i}", [PEDESTAL_HALF, PEDESTAL_HALF, (BOX_TOP - BOX_H) / 2],
                                    (0.5, 0.5, 0.55, 1)) for i in range(4)]
        self.boxes = [open_box(f"box{i}", BOX_INNER, BOX_H, BOX_WALL, BOX_RGBA) for i in range(4)]
        lid_half = BOX_INNER + BOX_WALL + 0.005
        self.lids = [fixed_box(f"lid{i}", [lid_half, lid_half, LID_HALF_T], LID_RGBA) for i in range(4)]
        self.drill, self._drill_cx, self._drill_hz = _drill("drill")
        return [self.table, *self.pedestals, *self.boxes, *self.lids, self.drill]

    def _set_static(self, obj, pos) -> None:
        self.sim.model.body_pos[self.body_id(obj.root_body)] = np.asarray(pos, float)

    def place_objects(self, rng: np.random.Generator) -> None:
        self._set_static(self.table, [TABLE_CENTRE[0], TABLE_CENTRE[1], TABLE_TOP / 2])
        azs = [BOX_AZ_DEG[0], BOX_AZ_DEG[1], -BOX_AZ_DEG[0], -BOX_AZ_DEG[1]]  # left front/back, right front/back
        self.open_index = int(rng.integers(4))
        self.box_centres = []
        for i, az in enumerate(azs):
            a = np.radians(az + rng.uniform(-2.0, 2.0))
            r = BOX_R + rng.uniform(-0.02, 0.02)
            c = np.array([r * np.cos(a), r * np.sin(a), BOX_TOP - BOX_H / 2])
            self.box_centres.append(c)
            self._set_static(self.pedestals[i], [c[0], c[1], (BOX_TOP - BOX_H) / 2])
            self._set_static(self.boxes[i], c)
            self._set_static(self.lids[i], FAR if i == self.open_index else [c[0], c[1], BOX_TOP + LID_HALF_T])
        self.side = "left" if azs[self.open_index] > 0 else "right"
        axis = np.array([rng.uniform(*DRILL_X), rng.uniform(*DRILL_Y)])
        # the composite's origin is its bounding-box centre; the handle axis sits _drill_cx behind it
        self.set_free_pose(self.drill, [axis[0] + self._drill_cx, axis[1], TABLE_TOP + self._drill_hz + 0.001])

    def cue_body_names(self) -> list[str]:
        return [self.boxes[self.open_index].root_body]

    def drill_pos(self) -> np.ndarray:
        return self.body_pos(self.drill.root_body)

    def handle_axis_bottom(self) -> np.ndarray:
        """World point on the handle axis at the drill's bottom face (follows the drill's pose)."""
        rot = mat_from_quat_wxyz(self.body_quat(self.drill.root_body))
        return self.drill_pos() + rot @ np.array([-self._drill_cx, 0.0, -self._drill_hz])

    def _box_containing(self) -> int | None:
        p = self.drill_pos()  # bounding-box centre: robust to the tall drill leaning inside the box
        for i, c in enumerate(self.box_centres):
            if np.all(np.abs(p[:2] - c[:2]) < BOX_INNER + BOX_WALL) and p[2] < BOX_TOP + self._drill_hz:
                return i
        return None

    def held(self) -> bool:
        return self.holding(self.drill)  # since success_version 2 (mindmap.tasks), a closed hand touching it counts

    def success(self) -> bool:
        return self._box_containing() == self.open_index and not self.held()

    def failure_reason(self) -> str | None:
        if self.success():
            return None
        if self.held():
            return "still_held"
        p = self.handle_axis_bottom()
        if abs(p[0] - TABLE_CENTRE[0]) < TABLE_HALF[0] and abs(p[1]) < TABLE_HALF[1] and abs(p[2] - TABLE_TOP) < 0.02:
            return "not_picked"
        near = [i for i, c in enumerate(self.box_centres) if np.linalg.norm(p[:2] - c[:2]) < BOX_INNER + 0.03]
        if near and near[0] != self.open_index:
            return "wrong_target"
        return "dropped_object"


class DrillInBoxExpert(HumanoidExpert):
    """Scan left and right, grasp the handle with the hand on the open box's side, carry, drop in."""

    def plan(self):
        env: DrillInBoxEnv = self.env
        yield from self.scan([SCAN_YAW, -SCAN_YAW])
        axis = env.handle_axis_bottom() + [0.0, 0.0, GRASP_Z]
        yield from self.pick(env.side, axis)
        centre = env.box_centres[env.open_index]
        hand_yaw = float(np.arctan2(centre[1], centre[0]))
        # the drill turns with the hand: put its footprint centre (not the handle) over the box centre
        drill_yaw = yaw_from_quat_wxyz(env.body_quat(env.drill.root_body)) + hand_yaw - GRASP_YAW[env.side]
        target = centre - env._drill_cx * np.array([np.cos(drill_yaw), np.sin(drill_yaw), 0.0])
        target[2] = BOX_TOP
        yield from self.carry_to(env.side, target, carry_z=TABLE_TOP + GRASP_Z + 0.15,
                                 drop_dz=GRASP_Z - 0.07, hand_yaw=hand_yaw)
        # drill bottom 7 cm below the rim, 3 cm above the floor: released higher, the body could hang on the open
        # hand's thumb and the retreat dragged it out of the box (seeds 18, 26, 29; results/memory_check)


ENV_CLASS = DrillInBoxEnv


def make_env(task_cfg) -> DrillInBoxEnv:
    return DrillInBoxEnv(get_task("drill_in_box"), task_cfg)


def make_expert(env: DrillInBoxEnv) -> DrillInBoxExpert:
    return DrillInBoxExpert(env)

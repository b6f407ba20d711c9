"""Summary of humanoid grasp_check tables along the palm normal: for every first close with the expert's hand, the
keypose error (dx, dy, dz) projected on that hand's palm normal n, the direction the side grasp slides in
(mindmap/tasks/humanoid/expert.py: palm_normal at GRASP_YAW). Negative = short of the expert's grasp (the hand stops
before it), positive = deeper. The probe (results/grasp_tolerance/) says which range holds: for the v2 expert 0 to
+6 cm (-1: 4 of 8 seeds), for task.grasp_depth=0.025 -2 to +2 cm; "in the holding range" counts those.

    .venv/bin/python experiments/studies/grasp_check/palm_summary.py results/grasp_check/drill_in_box-*.md
"""
import csv
import io
import re
import statistics
import sys

import numpy as np

from mindmap.tasks.humanoid.expert import GRASP_YAW, palm_normal
from mindmap.tasks.humanoid.gr1 import ARMS

HOLDS = {"v2": (0.0, 6.0), "depth2.5": (-2.0, 2.0)}  # cm along n that held 8 of 8 seeds in the probe


def palm_components(eef: int, d: np.ndarray) -> tuple[float, float]:
    """(along, across): offset d (world, any unit) split along end effector eef's palm normal at its grasp yaw
    (positive: deeper than the reference) and the length of the rest, in d's unit."""
    n = palm_normal(ARMS[eef], GRASP_YAW[ARMS[eef]])
    along = float(d @ n)
    return along, float(np.linalg.norm(d - along * n))


def main(paths: list[str]) -> None:
    print("| file | first closes with the expert's hand | along n, median / p10 / p90 (cm) | short (< 0) "
          "| in the holding range | across n, median (cm) |\n|---|---|---|---|---|---|")
    for path in paths:
        text = open(path).read()
        rows = list(csv.DictReader(io.StringIO(text.split("```csv\n")[1].split("```")[0])))
        lo, hi = HOLDS["depth2.5" if "depth2.5" in path else "v2"]
        along, across = [], []
        for r in rows:
            if r["arm"] == "-1" or r["arm"] != r["expert_arm"]:
                continue
            a, c = palm_components(int(r["arm"]), np.array([float(r["dx_cm"]), float(r["dy_cm"]), float(r["dz_cm"])]))
            along.append(a)
            across.append(c)
        if not along:
            continue
        p10, p90 = np.percentile(along, [10, 90])
        held = sum(lo <= a <= hi for a in along)
        name = re.sub(r".*/", "", path)
        print(f"| {name} | {len(along)} | {statistics.median(along):+.1f} / {p10:+.1f} / {p90:+.1f} "
              f"| {sum(a < 0 for a in along)} | {held} ({lo:+.0f} to {hi:+.0f}) | {statistics.median(across):.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])

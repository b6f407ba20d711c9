"""Which cube did the policy's first grasp go for? experiments/studies/grasp_check/grasp_check.py reports the first closing keypose relative
to the expert's grasp of the green cube (the first to stack); this counts, per report, the cube whose spawn point
(world xy, metres, from the episode's seed) is nearest that keypose, and how often it was within 2.5 cm of it.

    .venv/bin/python experiments/studies/cube_check/first_grasp_cube.py results/grasp_check/cube_stacking-<name>.md ...

The keypose's xy is the expert's grasp point (the green cube's spawn point; grasp_check's moved_cm says it was
not pushed first) plus the reported dx, dy. The cubes are 5 cm and spawn at least MIN_SEP apart.
"""
import csv
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from mindmap.config import TaskConfig
from mindmap.tasks.arm.cube_stacking import MIN_SEP, ORDER, make_env

env = make_env(TaskConfig(name="cube_stacking", image_size=32))
try:
    print(f"Cube centres spawn at least {100 * MIN_SEP:.0f} cm apart.\n\n"
          "| report | episodes | first grasp nearest red / green / blue | within 2.5 cm of that cube |\n|---|---|---|---|")
    for report in map(Path, sys.argv[1:]):
        rows = list(csv.DictReader(report.read_text().split("```csv\n")[1].split("```")[0].splitlines()))
        nearest, close = Counter(), 0
        for row in rows:
            if int(row["decision"]) == 0:
                nearest["never closed"] += 1
                continue
            env.reset(int(row["seed"]))
            spawn = {c: env.cube_pos(c)[:2] for c in ORDER}
            grasp = spawn["green"] + np.array([float(row["dx_cm"]), float(row["dy_cm"])]) / 100
            colour = min(ORDER, key=lambda c: np.linalg.norm(grasp - spawn[c]))
            nearest[colour] += 1
            close += np.linalg.norm(grasp - spawn[colour]) < 0.025
        counts = " / ".join(str(nearest[c]) for c in ORDER) + (
            f" (never closed {nearest['never closed']})" if nearest["never closed"] else "")
        print(f"| {report.stem} | {len(rows)} | {counts} | {close} |")
finally:
    env.close()

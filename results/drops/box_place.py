"""drill_in_box: success and wrong boxes against where the episode's open box stood, per evaluation run.

The four boxes stand at azimuth +62 / +100 deg (left front / back) and -62 / -100 deg (right), 0.55 m from the
robot (mindmap/sim/humanoid/drill_in_box.py). A policy that reads only the open box's side off its camera drops
the drill into the box it saw most often; this table says which place that is. The open box of each episode seed
is read off the task env after its reset, as evaluation draws it.

    .venv/bin/python results/drops/box_place.py results/paper/episodes/drill_in_box-*/episodes.csv
"""
import csv
import sys
from pathlib import Path

from mindmap.config import task_config
from mindmap.sim import get_task

PLACES = ("front (62 deg)", "back (100 deg)")  # the open box's place; box indices 0, 2 front and 1, 3 back


def open_box_places(seeds: set[int]) -> dict[int, int]:
    """Episode seed -> 0 where the open box is a front box, 1 where it is a back one."""
    env = get_task("drill_in_box").make_env(task_config("drill_in_box"))
    places = {}
    for seed in sorted(seeds):
        env.reset(seed)
        places[seed] = env.open_index % 2
    return places


def main(paths: list[str]) -> int:
    runs = {path: list(csv.DictReader(open(path, newline=""))) for path in paths}
    places = open_box_places({int(row["seed"]) for rows in runs.values() for row in rows})
    print("| run | " + " | ".join(f"open box {p}: success / wrong box / episodes" for p in PLACES) + " | all |")
    print("|---" * (len(PLACES) + 2) + "|")
    for path, rows in runs.items():
        cells, total = [], 0
        for place in range(len(PLACES)):
            here = [row for row in rows if places[int(row["seed"])] == place]
            hits = sum(row["success"] == "True" for row in here)
            wrong = sum(row["failure_reason"] == "wrong_target" for row in here)
            cells.append(f"{hits} / {wrong} / {len(here)}")
            total += hits
        print(f"| `{Path(path).parent.name}` | " + " | ".join(cells) + f" | {total}/{len(rows)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

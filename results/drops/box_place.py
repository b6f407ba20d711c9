"""drill_in_box: success and wrong boxes against where the episode's open box stood, per evaluation run.

The four boxes stand at azimuth +62 / +100 deg (left front / back) and -62 / -100 deg (right), 0.55 m from the
robot (mindmap/sim/humanoid/drill_in_box.py). Which of a side's two boxes is open must be remembered; a policy
without memory drops the drill into the place it saw most often, and this table says which place that is. The open box of each episode seed
is read off the task env after its reset, as evaluation draws it.

    .venv/bin/python results/drops/box_place.py results/paper/episodes/drill_in_box-*/episodes.csv
"""
import sys
from pathlib import Path

from mindmap.config import task_config
from mindmap.evaluate import read_episodes_csv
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
    runs = {path: read_episodes_csv(Path(path)) for path in paths}
    places = open_box_places({episode.seed for episodes in runs.values() for episode in episodes})
    print("| run | " + " | ".join(f"open box {p}: success / wrong box / episodes" for p in PLACES) + " | all |")
    print("|---" * (len(PLACES) + 2) + "|")
    for path, episodes in runs.items():
        cells = []
        for place in range(len(PLACES)):
            here = [e for e in episodes if places[e.seed] == place]
            wrong = sum(e.failure_reason == "wrong_target" for e in here)
            cells.append(f"{sum(e.success for e in here)} / {wrong} / {len(here)}")
        total = sum(e.success for e in episodes)
        print(f"| `{Path(path).parent.name}` | " + " | ".join(cells) + f" | {total}/{len(episodes)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
